"""A small decode path for LLaMA checkpoints: the same weights as `LlamaForCausalLM`, run by plain torch ops
with a preallocated KV cache.

Why: for the models this project embeds (a few million parameters) a transformers forward is mostly Python
dispatch (decorators, output capturing, hub-kernel wrappers, DynamicCache bookkeeping), not arithmetic. This
module computes the same function — RMSNorm, rotary embeddings, grouped-query attention, SiLU MLP, tied or
untied head, biases when the config has them — in about thirty tensor ops per layer.

On the CPU in float32 the same ops run in numpy: a one-row product there (OpenBLAS) reads the weights about
twice as fast as torch's, and at this size a decode step is bound by reading the weights (4 layers of a 256-wide
model are about 12 MB, more than the L2 cache). Other dtypes and devices stay in torch.

Scope: `model_type == "llama"` with a rotary embedding that does not depend on the sequence length. Anything
else (`unsupported` says why) is decoded by transformers (`GenerationConfig.backend`). A peft LoRA model is
decoded from a merged copy (the caller's model is left as it is). The weights are the model's own tensors
(the projections that share an input are concatenated once: a copy), so a Generator must be rebuilt after its
model's weights change.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F

STATIC_ROPE = ("default", "linear", "llama3", "yarn")  # inv_freq and scaling fixed at load time


def _base(model):
    """The plain transformers model inside a peft wrapper (or the model itself)."""
    return model.get_base_model() if hasattr(model, "get_base_model") else model


def unsupported(model) -> str | None:
    """Why the fast path cannot run `model` (None when it can)."""
    base = _base(model)
    cfg = getattr(base, "config", None)
    if cfg is None or getattr(cfg, "model_type", None) != "llama":
        return f"model_type {getattr(cfg, 'model_type', None)!r} is not 'llama'"
    if getattr(cfg, "hidden_act", "silu") != "silu":
        return f"hidden_act {cfg.hidden_act!r} is not 'silu'"
    rope = getattr(base.model, "rotary_emb", None)
    if rope is None or not hasattr(rope, "inv_freq"):
        return "no rotary embedding with an inv_freq buffer"
    rope_type = getattr(rope, "rope_type", "default")
    if rope_type not in STATIC_ROPE:
        return f"rope_type {rope_type!r} depends on the sequence length"
    if hasattr(model, "peft_config"):
        kinds = {str(getattr(c, "peft_type", "")) for c in model.peft_config.values()}
        if not kinds <= {"LORA", "PeftType.LORA"}:
            return f"peft adapter type {sorted(kinds)} is not LoRA"
    return None


def _merged(model):
    """A plain LlamaForCausalLM with a peft LoRA adapter merged in (a copy: `model` stays unmerged)."""
    if not hasattr(model, "peft_config"):
        return model
    return copy.deepcopy(model).merge_and_unload()


class _Linear:
    """One or more nn.Linear sharing their input, as one (in, out) matrix: fewer calls per token, and
    `x @ W` with W stored input-major is faster on the CPU than `F.linear`'s transposed product."""

    __slots__ = ("weight", "bias", "np_weight", "np_bias")

    def __init__(self, *linears):
        self.weight = torch.cat([lin.weight.detach() for lin in linears]).t().contiguous()
        biases = [lin.bias for lin in linears]
        self.bias = None if all(b is None for b in biases) else torch.cat(
            [b.detach() if b is not None else self.weight.new_zeros(lin.out_features)
             for b, lin in zip(biases, linears)])
        self.np_weight = self.np_bias = None

    def to_numpy(self) -> None:
        """Keep numpy views of the weights (CPU float32 only: they share the tensors' memory)."""
        self.np_weight = self.weight.numpy()
        self.np_bias = None if self.bias is None else self.bias.numpy()

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return x @ self.weight if self.bias is None else torch.addmm(self.bias, x, self.weight)

    def np(self, x: np.ndarray) -> np.ndarray:
        y = x @ self.np_weight
        if self.np_bias is not None:
            y += self.np_bias
        return y


class _Layer:
    __slots__ = ("ln1", "qkv", "o", "ln2", "gate_up", "down")

    def __init__(self, layer):
        a, m = layer.self_attn, layer.mlp
        self.ln1 = layer.input_layernorm.weight.detach()
        self.ln2 = layer.post_attention_layernorm.weight.detach()
        self.qkv = _Linear(a.q_proj, a.k_proj, a.v_proj)
        self.o = _Linear(a.o_proj)
        self.gate_up = _Linear(m.gate_proj, m.up_proj)
        self.down = _Linear(m.down_proj)


class KVCache:
    """Keys and values of every layer for up to `capacity` positions; `length` of them are filled."""

    def __init__(self, layers: int, kv_heads: int, head_dim: int, capacity: int, dtype, device,
                 numpy: bool = False):
        shape = (layers, kv_heads, capacity, head_dim)
        if numpy:  # the numpy engine's cache (float32)
            self.k, self.v = np.zeros(shape, np.float32), np.zeros(shape, np.float32)
        else:
            self.k = torch.zeros(shape, dtype=dtype, device=device)
            self.v = torch.zeros(shape, dtype=dtype, device=device)
        self.length = 0

    @property
    def capacity(self) -> int:
        return self.k.shape[2]

    def get_seq_length(self) -> int:
        return self.length

    def crop_to(self, length: int) -> None:
        self.length = min(self.length, length)

    def reserve(self, positions: int) -> None:
        """Room for `positions` (grown by copying, doubling, when a call needs more)."""
        if positions <= self.capacity:
            return
        n = max(positions, 2 * self.capacity)
        for name in ("k", "v"):
            old = getattr(self, name)
            shape = (old.shape[0], old.shape[1], n, old.shape[3])
            new = np.zeros(shape, old.dtype) if isinstance(old, np.ndarray) else old.new_zeros(shape)
            new[:, :, : self.length] = old[:, :, : self.length]
            setattr(self, name, new)


class FastLlama:
    """`logits = FastLlama(model).forward(ids, cache)`: next-token logits (1, V) of the last id, the cache
    extended by `ids`. Same numbers as `model(input_ids=..., cache=...)` up to float rounding."""

    def __init__(self, model, engine: str = "auto"):
        """engine: "numpy" (CPU, float32), "torch", or "auto" (numpy where it can run, else torch)."""
        if engine not in ("auto", "numpy", "torch"):
            raise ValueError(f"fast decode engine {engine!r}: use 'auto', 'numpy' or 'torch'")
        why = unsupported(model)
        if why is not None:
            raise ValueError(f"fast decode path: {why}")
        base = _base(_merged(model))
        cfg, inner = base.config, base.model
        self.config = cfg
        self.heads = cfg.num_attention_heads
        self.kv_heads = getattr(cfg, "num_key_value_heads", None) or self.heads
        self.head_dim = getattr(cfg, "head_dim", None) or cfg.hidden_size // self.heads
        self.eps = float(cfg.rms_norm_eps)
        self.max_positions = int(cfg.max_position_embeddings)
        self.embed = inner.embed_tokens.weight
        self.layers = [_Layer(layer) for layer in inner.layers]
        self.norm = inner.norm.weight.detach()
        self.head = _Linear(base.lm_head)
        self.dtype, self.device = self.embed.dtype, self.embed.device
        self._shape = (cfg.hidden_size,)
        self.scale = self.head_dim ** -0.5
        half = self.head_dim // 2
        # rotate_half(x) = x @ R: a signed permutation, so the product is exact
        eye = torch.eye(half, dtype=self.dtype, device=self.device)
        self.rotate_half = torch.zeros(self.head_dim, self.head_dim, dtype=self.dtype, device=self.device)
        self.rotate_half[half:, :half] = -eye
        self.rotate_half[:half, half:] = eye
        rope = inner.rotary_emb
        self.inv_freq = rope.inv_freq.detach().float().to(self.device)
        self.rope_scale = float(getattr(rope, "attention_scaling", 1.0))
        self.cos = self.sin = torch.zeros(0, self.head_dim, dtype=self.dtype, device=self.device)
        numpy_ok = self.device.type == "cpu" and self.dtype == torch.float32
        if engine == "numpy" and not numpy_ok:
            raise ValueError(f"fast decode engine 'numpy' needs a float32 model on the CPU, not {self.dtype} "
                             f"on {self.device}")
        self.engine = "numpy" if numpy_ok and engine != "torch" else "torch"
        if self.engine == "numpy":
            for L in self.layers:
                for lin in (L.qkv, L.o, L.gate_up, L.down):
                    lin.to_numpy()
            self.head.to_numpy()
            self.np_embed = self.embed.detach().numpy()
            self.np_norm = self.norm.numpy()
            self.np_ln = [(L.ln1.numpy(), L.ln2.numpy()) for L in self.layers]
        self._rope_table(min(self.max_positions, 1024))

    def _rope_table(self, positions: int) -> None:
        """cos/sin for positions 0..n-1, computed as transformers does per call (float32, then the model dtype);
        grown on demand (transformers' default rotary embedding does not stop at max_position_embeddings)."""
        if positions <= len(self.cos):
            return
        n = max(positions, 2 * len(self.cos))
        freqs = torch.arange(n, dtype=torch.float32, device=self.device)[:, None] * self.inv_freq[None, :]
        emb = torch.cat((freqs, freqs), dim=-1)
        self.cos = (emb.cos() * self.rope_scale).to(self.dtype)
        self.sin = (emb.sin() * self.rope_scale).to(self.dtype)
        if self.engine == "numpy":
            self.np_cos, self.np_sin = self.cos.numpy(), self.sin.numpy()

    def new_cache(self, capacity: int) -> KVCache:
        return KVCache(len(self.layers), self.kv_heads, self.head_dim, capacity, self.dtype, self.device,
                       numpy=self.engine == "numpy")

    def _rms(self, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        # as LlamaRMSNorm: in float32, the weight applied after casting back
        if x.dtype != torch.float32:
            h = x.float()
            return weight * (h * torch.rsqrt(h.pow(2).mean(-1, keepdim=True) + self.eps)).to(x.dtype)
        return weight * F.rms_norm(x, self._shape, eps=self.eps)

    def forward(self, ids: list[int], cache: KVCache, all_logits: bool = False) -> torch.Tensor:
        """Next-token logits (1, V) after the last of `ids`; with `all_logits`, (len(ids), V): row i after ids[i]."""
        if self.engine == "numpy":
            return torch.from_numpy(self._forward_np(ids, cache, all_logits))
        return self._forward_torch(ids, cache, all_logits)

    def _rms_np(self, x: np.ndarray, weight: np.ndarray) -> np.ndarray:
        # einsum: the row sums of squares without np.mean's Python overhead (a step makes 9 of these calls)
        ms = np.einsum("ij,ij->i", x, x)[:, None] * np.float32(1.0 / x.shape[-1])
        return weight * (x * (1.0 / np.sqrt(ms + np.float32(self.eps))))

    def _forward_np(self, ids: list[int], cache: KVCache, all_logits: bool = False) -> np.ndarray:
        """The torch forward's ops in numpy (float32 throughout)."""
        n, start = len(ids), cache.length
        end = start + n
        cache.reserve(end)
        self._rope_table(end)
        x = self.np_embed[np.asarray(ids)]  # (n, hidden), a copy
        cos, sin = self.np_cos[start:end], self.np_sin[start:end]
        hd, H, KV = self.head_dim, self.heads, self.kv_heads
        g, half, qk = H // KV, hd // 2, H + KV
        inter = self.config.intermediate_size
        future = None  # (n, end): True where a new position would attend to a later one
        if n > 1:
            future = np.arange(end)[None, :] > (start + np.arange(n))[:, None]
        for li, L in enumerate(self.layers):
            ln1, ln2 = self.np_ln[li]
            qkv = L.qkv.np(self._rms_np(x, ln1)).reshape(n, qk + KV, hd).transpose(1, 0, 2)  # (heads, n, hd)
            a = qkv[:qk]
            rot = a * cos  # rotary embedding: x * cos + rotate_half(x) * sin
            rot[..., :half] -= a[..., half:] * sin[:, :half]
            rot[..., half:] += a[..., :half] * sin[:, half:]
            keys, values = cache.k[li], cache.v[li]
            keys[:, start:end] = rot[H:]
            values[:, start:end] = qkv[qk:]
            keys, values = keys[:, :end], values[:, :end]
            # query head h reads key/value head h // g; (KV, g * n, hd) against (KV, end, hd)
            q = rot[:H].reshape(KV, g * n, hd)
            w = (q @ keys.transpose(0, 2, 1)) * self.scale  # (KV, g * n, end)
            if future is not None:
                w = w.reshape(KV, g, n, end)
                w[:, :, future] = -np.inf
                w = w.reshape(KV, g * n, end)
            w = np.exp(w - w.max(axis=-1, keepdims=True))
            w /= w.sum(axis=-1, keepdims=True)
            att = (w @ values).reshape(H, n, hd).transpose(1, 0, 2).reshape(n, H * hd)
            x = x + L.o.np(att)
            gu = L.gate_up.np(self._rms_np(x, ln2))
            gate, up = gu[:, :inter], gu[:, inter:]
            x = x + L.down.np(gate / (1.0 + np.exp(-gate)) * up)
        cache.length = end
        return self.head.np(self._rms_np(x if all_logits else x[-1:], self.np_norm))

    @torch.inference_mode()
    def _forward_torch(self, ids: list[int], cache: KVCache, all_logits: bool = False) -> torch.Tensor:
        n, start = len(ids), cache.length
        end = start + n
        cache.reserve(end)
        self._rope_table(end)
        x = self.embed[torch.tensor(ids, device=self.device)]  # (n, hidden)
        cos, sin = self.cos[start:end], self.sin[start:end]  # (n, head_dim)
        hd, H, KV = self.head_dim, self.heads, self.kv_heads
        qk = H + KV
        mask = None  # a causal mask is only needed when several new positions attend to each other
        if n > 1:
            mask = torch.ones(n, end, dtype=torch.bool, device=self.device).tril(diagonal=start)
        for li, L in enumerate(self.layers):
            qkv = L.qkv(self._rms(x, L.ln1)).view(n, qk + KV, hd).transpose(0, 1)  # (heads, n, hd)
            # rotary embedding of queries and keys together: x * cos + rotate_half(x) * sin
            rot = torch.addcmul(qkv[:qk] * cos, qkv[:qk] @ self.rotate_half, sin)
            keys, values = cache.k[li], cache.v[li]
            keys[:, start:end] = rot[H:]
            values[:, start:end] = qkv[qk:]
            keys, values = keys[:, :end], values[:, :end]
            if n == 1:  # one query: three small products beat scaled_dot_product_attention's dispatch
                q = rot[:H].view(KV, H // KV, hd)  # query head h reads key/value head h // (H / KV)
                w = torch.softmax(torch.bmm(q, keys.transpose(1, 2)) * self.scale, dim=-1)
                att = torch.bmm(w, values).view(1, H * hd)
            else:
                att = F.scaled_dot_product_attention(rot[None, :H], keys[None], values[None], attn_mask=mask,
                                                     enable_gqa=H != KV)[0].transpose(0, 1).reshape(n, H * hd)
            x = x + L.o(att)
            gate, up = L.gate_up(self._rms(x, L.ln2)).chunk(2, dim=-1)
            x = x + L.down(F.silu(gate) * up)
        cache.length = end
        return self.head(self._rms(x if all_logits else x[-1:], self.norm))
