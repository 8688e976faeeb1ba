"""Constrained decoding: a transformers `LogitsProcessor` that only lets the model write text the chain
grammar (`chain.grammar_regex`) can still complete, and end-of-sequence only once the answer is complete.

How: the grammar is one regular expression; `regex` answers "is this text a prefix of some match" with
`partial=True`. Per step we find the characters that may come next, take the tokens that start with one of
them (indexed once per tokenizer), and check those in descending logit order until `keep` pass — for
greedy decoding that is usually the first one checked. Everything else is set to -inf. The result is still
parsed afterwards (`chain.parse`); the grammar makes a parse failure impossible unless the token budget
runs out.
"""

from __future__ import annotations

import string

import numpy as np
import regex
import torch
from transformers import LogitsProcessor

from .chain import grammar_regex

_CHARSET = set(string.ascii_letters + string.digits + " _:;-\n")


def token_strings(tokenizer) -> list[str]:
    """The text each token id adds when decoded after others (byte-level BPE and sentencepiece)."""
    n = len(tokenizer)
    toks = tokenizer.convert_ids_to_tokens(list(range(n)))
    if any(isinstance(t, str) and t.startswith("\u2581") for t in toks[:5000]):  # sentencepiece
        out = []
        for t in toks:
            t = t or ""
            if t.startswith("<0x") and t.endswith(">") and len(t) == 6:
                out.append(chr(int(t[3:5], 16)))
            else:
                out.append(t.replace("\u2581", " "))
        return out
    return [tokenizer.decode([i], skip_special_tokens=False, clean_up_tokenization_spaces=False) for i in range(n)]


class GrammarLogitsProcessor(LogitsProcessor):
    """Masks logits to the chain grammar. Usable with `model.generate(logits_processor=[...])` (pass
    `prompt_length`) or step by step through `mask(new_ids, logits)`.

    frame_mode: one of `chain.FRAME_MODES` ("ego", "route", "route_delta"), the trajectory frame the
    grammar allows (ValueError otherwise); ignored when an explicit `pattern` is given."""

    def __init__(self, tokenizer, frame_mode: str = "ego", pattern: str | None = None, prompt_length: int = 0):
        self.pattern = regex.compile(pattern or grammar_regex(frame_mode))
        self.eos = tokenizer.eos_token_id
        self.special = set(tokenizer.all_special_ids)
        strings = token_strings(tokenizer)
        self.strings = strings
        usable = np.array([bool(s) and i not in self.special and set(s) <= _CHARSET for i, s in enumerate(strings)])
        self.by_first: dict[str, np.ndarray] = {}
        for c in _CHARSET:
            self.by_first[c] = np.array([i for i, s in enumerate(strings) if usable[i] and s[0] == c], dtype=np.int64)
        self.usable_ids = np.flatnonzero(usable)
        self.first = [s[0] if s else "" for s in strings]
        self.prompt_length = prompt_length
        self.vocab = len(strings)
        self._partial: dict[str, bool] = {}
        self._full: dict[str, bool] = {}
        self._ids: list[int] = []
        self._text = ""

    def reset(self, pattern: str | None = None) -> None:
        """Before an answer: drop the memo (the answers depend only on the text; it stays small), and switch
        to `pattern` when one is given (`regex` keeps recent compiled patterns: a few facts recur)."""
        self._partial.clear()
        self._full.clear()
        if pattern is not None and pattern != self.pattern.pattern:
            self.pattern = regex.compile(pattern)

    def text_of(self, new_ids) -> str:
        # incremental: a decode loop asks about the previous answer plus one token
        ids = [int(i) for i in new_ids]
        n = len(self._ids)
        if len(ids) >= n and ids[:n] == self._ids:
            text = self._text + "".join(self.strings[i] for i in ids[n:])
        else:
            text = "".join(self.strings[i] for i in ids)
        self._ids, self._text = ids, text
        return text

    def _ok(self, text: str) -> bool:
        # memoised: the next step asks again about the text this step accepted (and its first characters)
        ok = self._partial.get(text)
        if ok is None:
            if len(self._partial) > 100_000:  # used through __call__ (no reset between answers)
                self._partial.clear()
            ok = self._partial[text] = self.pattern.fullmatch(text, partial=True) is not None
        return ok

    def _complete(self, text: str) -> bool:
        done = self._full.get(text)
        if done is None:
            if len(self._full) > 100_000:
                self._full.clear()
            done = self._full[text] = self.pattern.fullmatch(text) is not None
        return done

    def is_complete(self, new_ids) -> bool:
        return self._complete(self.text_of(new_ids))

    def can_continue(self, new_ids) -> bool:
        text = self.text_of(new_ids)
        return any(self._ok(text + c) for c in _CHARSET)

    _TOP = 64  # tokens looked at before falling back to every token the grammar's next character allows

    def allowed(self, text: str, scores: np.ndarray, keep: int) -> list[int]:
        """Up to `keep` allowed token ids, the highest-scoring first (EOS included when complete); ties in
        score go to the lower token id.

        The `_TOP` best-scoring usable tokens are checked first (the model's own choice is nearly always
        allowed, so a step costs a few regex checks); only when fewer than `keep` of them pass is every
        candidate checked. Both give the same list: the first `keep` passing tokens in score order."""
        out: list[int] = [self.eos] if self.eos is not None and self._complete(text) else []
        want = keep + len(out)
        usable = self.usable_ids[self.usable_ids < len(scores)]
        top = usable
        if len(usable) > self._TOP:
            top = usable[np.argpartition(-scores[usable], self._TOP - 1)[: self._TOP]]
        first_ok: dict[str, bool] = {}
        for i in top[np.lexsort((top, -scores[top]))]:
            c = self.first[i]
            if c not in first_ok:
                first_ok[c] = self._ok(text + c)
            if first_ok[c] and self._ok(text + self.strings[i]):
                out.append(int(i))
                if len(out) >= want:
                    return out
        if len(top) < len(usable):  # the best-scoring tokens were not enough: all the candidates, in order
            out = out[: want - keep]
            firsts = [c for c in sorted(_CHARSET) if self._ok(text + c)]
            cand = np.concatenate([self.by_first[c] for c in firsts]) if firsts else np.zeros(0, np.int64)
            cand = cand[cand < len(scores)]
            for i in cand[np.lexsort((cand, -scores[cand]))]:
                if self._ok(text + self.strings[i]):
                    out.append(int(i))
                    if len(out) >= want:
                        break
        if not out and self.eos is not None:
            out.append(self.eos)  # grammar dead end (cannot happen for a well-formed pattern): stop
        return out

    def mask(self, new_ids, logits: torch.Tensor, keep: int = 1) -> torch.Tensor:
        """logits (1, V) -> logits with every disallowed token at -inf."""
        text = self.text_of(new_ids)
        row = logits[0].detach().float().cpu().numpy()
        ok = self.allowed(text, row, keep)
        if logits.device.type == "cpu" and logits.dtype == torch.float32:  # in numpy: fewer torch dispatches
            out = np.full(row.shape, -np.inf, np.float32)
            out[ok] = row[ok]
            return torch.from_numpy(out[None])
        masked = torch.full_like(logits, float("-inf"))
        idx = torch.tensor(ok, dtype=torch.long, device=logits.device)
        masked[0, idx] = logits[0, idx]
        return masked

    def __call__(self, input_ids: torch.LongTensor, scores: torch.FloatTensor) -> torch.FloatTensor:
        out = torch.empty_like(scores)
        for b in range(scores.shape[0]):
            out[b: b + 1] = self.mask(input_ids[b, self.prompt_length:].tolist(), scores[b: b + 1], keep=32)
        return out
