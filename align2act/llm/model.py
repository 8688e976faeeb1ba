"""Load a Hugging Face causal LM + tokenizer, build a tiny random LLaMA for tests, and decode.

Decoding is our own loop (greedy, or temperature + top-p) so that the KV cache of the fixed instruction
prefix can be computed once and reused: after each call the cache is cropped back to the prefix length.
Prompt and answer are tokenized as separate pieces (prefix | suffix | answer) in training and in decoding,
so the token boundary at the prefix is the same in both.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .chain import grammar_regex, stated_facts
from .config import GenerationConfig
from .draft import NgramDraft
from .prompt import alpaca_prefix, alpaca_suffix

# the names are config.DTYPE_NAMES (what a config may say)
DTYPES = {"fp32": torch.float32, "float32": torch.float32, "bf16": torch.bfloat16, "bfloat16": torch.bfloat16}


@dataclass
class GenerationResult:
    text: str
    prompt_tokens: int
    new_tokens: int
    seconds: float
    prefill_seconds: float
    prefix_cached: bool
    stopped: str  # "eos" | "max_new_tokens" | "grammar_complete"
    token_ids: list[int] = field(default_factory=list)
    backend: str = "transformers"  # "fast" | "transformers": the decode path that wrote it
    drafted: int = 0  # draft tokens checked (GenerationConfig.draft_tokens)
    accepted: int = 0  # ... of which the model chose (each saved a forward)


def resolve_dtype(dtype: str | torch.dtype) -> torch.dtype:
    if isinstance(dtype, torch.dtype):
        return dtype
    if dtype not in DTYPES:
        raise ValueError(f"dtype: {dtype!r} is not one of {sorted(DTYPES)}")
    return DTYPES[dtype]


def tiny_llama(tokenizer, hidden_size: int = 64, layers: int = 2, heads: int = 4, kv_heads: int = 2,
               intermediate_size: int = 128, seed: int = 0, max_position_embeddings: int = 4096,
               attention_bias: bool = False, mlp_bias: bool = False):
    """A random-weight LLaMA sized for tests (seconds on a CPU)."""
    from transformers import LlamaConfig, LlamaForCausalLM

    torch.manual_seed(seed)
    cfg = LlamaConfig(vocab_size=len(tokenizer), hidden_size=hidden_size, intermediate_size=intermediate_size,
                      num_hidden_layers=layers, num_attention_heads=heads, num_key_value_heads=kv_heads,
                      max_position_embeddings=max_position_embeddings, eos_token_id=tokenizer.eos_token_id,
                      pad_token_id=tokenizer.pad_token_id, bos_token_id=None, tie_word_embeddings=True,
                      attention_bias=attention_bias, mlp_bias=mlp_bias)
    return LlamaForCausalLM(cfg).eval()


def check_model_folder(path: str | Path) -> Path:
    """A model folder we will load: `config.json` and safetensors weights (one `model.safetensors` or an
    index and every shard it lists), each with a readable header covering the file. Pickled weights
    (`pytorch_model.bin`) are refused: `torch.load` of a pickle can run code. ValueError names the file."""
    path = Path(path).expanduser()   # configs may say ~/.cache/...
    if not path.exists():
        raise ValueError(f"model path: {str(path)!r} does not exist")
    if not path.is_dir():
        raise ValueError(f"model path: {str(path)!r} is not a folder")
    cfg = path / "config.json"
    try:
        config = json.loads(cfg.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: no config.json, not a model folder") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{cfg}: not readable JSON ({exc})") from None
    if not isinstance(config, dict):
        raise ValueError(f"{cfg}: expected a JSON object (got {type(config).__name__})")  # noqa: TRY004
    index = path / "model.safetensors.index.json"
    if (path / "model.safetensors").is_file():
        shards = [path / "model.safetensors"]
    elif index.is_file():
        try:
            weight_map = json.loads(index.read_text())["weight_map"]
            shards = [path / name for name in sorted(set(weight_map.values()))]
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"{index}: not a safetensors index ({type(exc).__name__}: {exc})") from None
    else:
        pickled = sorted(p.name for p in path.glob("*.bin")) + sorted(p.name for p in path.glob("*.pt*"))
        hint = f" ({', '.join(pickled)} is refused: pickled weights can run code when loaded)" if pickled else ""
        raise ValueError(f"{path}: no model.safetensors weights{hint}")
    for shard in shards:
        check_safetensors(shard)
    return path


def check_safetensors(file: Path) -> None:
    """The safetensors header is JSON and its tensors lie inside the file (a truncated download is caught
    here, with its name, instead of deep inside transformers)."""
    import struct

    try:
        size = file.stat().st_size
        with open(file, "rb") as f:
            head = f.read(8)
            if len(head) < 8:
                raise ValueError("shorter than its 8-byte header length")
            (n,) = struct.unpack("<Q", head)
            if n > min(size - 8, 100 << 20):
                raise ValueError(f"header length {n} runs past the end of the {size}-byte file")
            header = json.loads(f.read(n))
    except FileNotFoundError:
        raise ValueError(f"{file}: missing (listed in the safetensors index)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
        raise ValueError(f"{file}: not a readable safetensors file ({exc})") from None
    if not isinstance(header, dict):
        raise ValueError(f"{file}: safetensors header is not a JSON object")  # noqa: TRY004
    end = max((int(t["data_offsets"][1]) for k, t in header.items() if k != "__metadata__"
               and isinstance(t, dict) and isinstance(t.get("data_offsets"), list) and len(t["data_offsets"]) == 2),
              default=0)
    if 8 + n + end > size:
        raise ValueError(f"{file}: truncated: its tensors need {8 + n + end} bytes, the file has {size}")


def load_model(path: str | Path, dtype: str = "fp32", adapter: str | Path | None = None,
               add_biases: bool = False, device_map=None):
    """Any HF causal LM folder (config + safetensors) and its tokenizer. `add_biases` loads a LLaMA with
    `attention_bias=True, mlp_bias=True` and zero biases (the analogue of LLaMA-Accessory's bias tuning);
    `adapter` is a peft LoRA folder (safetensors). Weights load only from safetensors (never a pickle);
    a missing, truncated or inconsistent folder is a ValueError naming it. The weights load in `dtype`
    (never a full fp32 copy first), onto `device_map`'s devices when given (e.g. {"": "cuda:0"})."""
    from transformers import AutoConfig, AutoModelForCausalLM, AutoTokenizer

    path = check_model_folder(path)
    try:
        tokenizer = AutoTokenizer.from_pretrained(path)
        kwargs = {} if device_map is None else {"device_map": device_map}
        if add_biases:
            cfg = AutoConfig.from_pretrained(path)
            cfg.attention_bias, cfg.mlp_bias = True, True
            kwargs["config"] = cfg
        model = AutoModelForCausalLM.from_pretrained(path, dtype=resolve_dtype(dtype), use_safetensors=True, **kwargs)
    except (OSError, RuntimeError, KeyError, TypeError) as exc:  # transformers' errors for a broken folder
        raise ValueError(f"{path}: cannot load the model ({type(exc).__name__}: {_first_line(exc)})") from None
    if add_biases:
        zero_new_biases(model)
    if adapter is not None:
        from .lora import load_adapter
        model = load_adapter(model, adapter)
    return model.eval(), tokenizer


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:300] if text else type(exc).__name__


def zero_new_biases(model) -> None:
    """Biases that the checkpoint did not have come up randomly initialised; make them zero."""
    with torch.no_grad():
        for name, mod in model.named_modules():
            if isinstance(mod, torch.nn.Linear) and mod.bias is not None and name.split(".")[-1] != "lm_head":
                mod.bias.zero_()


def encode_pieces(tokenizer, instruction: str, inp: str,
                  output: str | None = None) -> tuple[list[int], list[int], list[int]]:
    """Token ids of (prefix, suffix, answer + eos), each tokenized on its own."""
    enc = lambda s: tokenizer(s, add_special_tokens=False)["input_ids"]  # noqa: E731
    bos = [tokenizer.bos_token_id] if getattr(tokenizer, "bos_token_id", None) is not None else []
    prefix = bos + enc(alpaca_prefix(instruction))
    suffix = enc(alpaca_suffix(inp))
    answer = [] if output is None else enc(output) + [tokenizer.eos_token_id]
    return prefix, suffix, answer


class Generator:
    """Decodes answers for prompts with one model; keeps the KV cache of the last instruction prefix."""

    def __init__(self, model, tokenizer, config: GenerationConfig = GenerationConfig(), frame_mode: str = "ego",
                 fast_engine: str = "auto"):
        """The fast path (`fast.FastLlama`, with `fast_engine`) is built on first use over the model's own
        weights; a LoRA model is merged into a copy for it. Rebuild the Generator after replacing the model's
        parameters."""
        self.model, self.tokenizer, self.config = model.eval(), tokenizer, config
        self.fast_engine = fast_engine
        self.frame_mode = frame_mode
        self.chain = True  # the answer writes the chain before the trajectory (PromptConfig.chain)
        self._prefix_key: tuple[int, ...] | None = None
        self._prefix_cache = None
        self._processor = None
        self._processor_mode: str | None = None
        self._fast = None  # FastLlama, or False when this model needs transformers
        self._last_answer: list[int] = []  # the previous answer's ids: a source of draft tokens

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def _grammar(self):
        # Rebuilt when the frame mode changes (LLMProposer sets it after construction).
        if self._processor is None or self._processor_mode != self.frame_mode:
            from .constrained import GrammarLogitsProcessor
            self._processor = GrammarLogitsProcessor(self.tokenizer, frame_mode=self.frame_mode)
            self._processor_mode = self.frame_mode
        return self._processor

    def _cache_kw(self) -> str:
        # transformers >= 5.2x names the argument `cache`; older releases `past_key_values`
        if not hasattr(self, "_cache_name"):
            import inspect
            base = getattr(self.model, "get_base_model", lambda: self.model)()
            params = inspect.signature(type(base).forward).parameters
            self._cache_name = "cache" if "cache" in params else "past_key_values"
        return self._cache_name

    def backend(self, config: GenerationConfig | None = None) -> str:
        """The decode path a call with `config` takes: "fast" (`fast.FastLlama`) or "transformers"."""
        want = (config or self.config).backend
        if want == "transformers":
            return "transformers"
        if self._fast is None:
            from .fast import FastLlama, unsupported

            why = unsupported(self.model)
            if why is not None:
                if want == "fast":
                    raise ValueError(f"generation.backend 'fast': {why}")
                self._fast = False  # auto: transformers decodes this model
            else:
                self._fast = FastLlama(self.model, engine=self.fast_engine)
        return "fast" if self._fast is not False else "transformers"

    @torch.no_grad()
    def _forward(self, ids: list[int], cache, all_logits: bool = False):
        """Next-token logits (1, V) in float32 after `ids` (with `all_logits`: (len(ids), V), row i after
        ids[i]); `cache` is extended by them."""
        if not isinstance(cache, _HFCache):
            return self._fast.forward(ids, cache, all_logits=all_logits).float()
        x = torch.tensor([ids], device=self.device)
        logits = self.model(input_ids=x, use_cache=True, **{self._cache_kw(): cache.cache}).logits[0]
        return (logits if all_logits else logits[-1:]).float()

    def _new_cache(self, backend: str, positions: int):
        if backend == "fast":
            return self._fast.new_cache(positions)
        from transformers import DynamicCache

        return _HFCache(DynamicCache())

    def generate(self, instruction: str, inp: str, config: GenerationConfig | None = None) -> GenerationResult:
        cfg = config or self.config
        threads = torch.get_num_threads()
        if cfg.num_threads is None or cfg.num_threads == threads:
            return self._generate(instruction, inp, cfg)
        torch.set_num_threads(cfg.num_threads)
        try:
            return self._generate(instruction, inp, cfg)
        finally:
            torch.set_num_threads(threads)

    @torch.no_grad()
    def _generate(self, instruction: str, inp: str, cfg: GenerationConfig) -> GenerationResult:
        t0 = time.perf_counter()
        backend = self.backend(cfg)
        prefix, suffix, _ = encode_pieces(self.tokenizer, instruction, inp)
        need = len(prefix) + len(suffix) + cfg.max_new_tokens
        key = (backend, tuple(prefix))
        cached = False
        if cfg.prefix_cache and self._prefix_key == key and self._prefix_cache is not None:
            cache = self._prefix_cache
            cache.crop_to(len(prefix))
            cached = True
            logits = self._forward(suffix, cache)
        elif cfg.prefix_cache:
            cache = self._new_cache(backend, need)
            self._forward(prefix, cache)
            self._prefix_key, self._prefix_cache = key, cache
            logits = self._forward(suffix, cache)
        else:
            cache = self._new_cache(backend, need)
            logits = self._forward(prefix + suffix, cache)
        t_prefill = time.perf_counter() - t0
        processor = self._grammar() if cfg.constrained else None
        if processor is not None:
            facts = stated_facts(inp) if cfg.tie_stated_facts and self.chain else None
            processor.reset(grammar_regex(self.frame_mode, facts=facts, chain=self.chain))
        gen = torch.Generator().manual_seed(cfg.seed)
        eos = self.tokenizer.eos_token_id
        k = cfg.draft_tokens if cfg.temperature == 0 else 0  # a draft is checked against the greedy choice
        draft = NgramDraft([self._last_answer, suffix]) if k else None
        new: list[int] = []
        stopped = "max_new_tokens"
        pending: list[int] = []  # draft tokens fed after the last chosen one; row j of `logits` follows j of them
        j = drafted = accepted = 0
        for _ in range(cfg.max_new_tokens):
            row = logits[j:j + 1]
            if processor is not None:
                row = processor.mask(new, row, keep=1 if cfg.temperature == 0 else 32)
            tok = _choose(row, cfg, gen)
            if tok == eos:
                stopped = "eos"
                break
            new.append(tok)
            if processor is not None and processor.is_complete(new) and not processor.can_continue(new):
                stopped = "grammar_complete"
                break
            if j < len(pending) and tok == pending[j]:  # the model chose the draft token: its row is computed
                j += 1
                accepted += 1
                continue
            if j < len(pending):  # it chose otherwise: the rest of the draft leaves the cache
                cache.crop_to(cache.get_seq_length() - (len(pending) - j))
            pending = draft.propose(new, min(k, cfg.max_new_tokens - len(new))) if draft else []
            drafted += len(pending)
            logits, j = self._forward([tok] + pending, cache, all_logits=bool(pending)), 0
        self._last_answer = new
        if cfg.prefix_cache:
            cache.crop_to(len(prefix))
        text = self.tokenizer.decode(new, skip_special_tokens=True, clean_up_tokenization_spaces=False)
        return GenerationResult(text, len(prefix) + len(suffix), len(new), time.perf_counter() - t0, t_prefill,
                                cached, stopped, new, backend, drafted, accepted)


class _HFCache:
    """A transformers DynamicCache with the fast cache's two methods."""

    def __init__(self, cache):
        self.cache = cache

    def get_seq_length(self) -> int:
        return self.cache.get_seq_length()

    def crop_to(self, length: int) -> None:
        # transformers 5 `crop` takes a negative count to remove
        extra = self.cache.get_seq_length() - length
        if extra > 0:
            self.cache.crop(-extra)


def _choose(logits: torch.Tensor, cfg: GenerationConfig, gen: torch.Generator) -> int:
    if cfg.temperature == 0:
        return int(torch.argmax(logits[0]))
    probs = torch.softmax(logits[0] / cfg.temperature, dim=-1)
    sp, si = torch.sort(probs, descending=True)
    cum = torch.cumsum(sp, dim=0)
    keep = cum - sp < cfg.top_p  # always keeps the most likely token
    sp = torch.where(keep, sp, torch.zeros_like(sp))
    j = int(torch.multinomial(sp / sp.sum(), 1, generator=gen))
    return int(si[j])
