"""Draft tokens for greedy decoding, looked up in text the model has already seen or written.

Why: a decode step of a small model on the CPU is bound by reading its weights, so checking several tokens
in one forward costs about as much as writing one. Consecutive answers of a planner (a second apart) repeat
most of the chain and the shape of the trajectory, and an answer repeats what its prompt states (the light,
the stop line). So the tokens that followed the same few tokens there are a good guess; the model checks the
guess, and only the tokens it would have chosen itself are kept (`Generator`), so the answer is unchanged.
This is prompt-lookup decoding (n-gram drafts) with the previous answer as a second source.
"""

from __future__ import annotations

from collections import defaultdict


class NgramDraft:
    """Up to `k` tokens that followed the last `n` tokens (n = `max_n` .. 1) in one of the sources; the
    occurrence nearest to `position` (the answer's length so far, in the source's own positions) wins, since
    answers of the same template line up."""

    def __init__(self, sources: list[list[int]], max_n: int = 3):
        self.max_n = max_n
        self.sources = [list(s) for s in sources if s]
        # (source index, n-gram) -> positions just after it
        self._index: dict[tuple, list[int]] = defaultdict(list)
        for si, src in enumerate(self.sources):
            for n in range(1, max_n + 1):
                for i in range(len(src) - n):
                    self._index[(si, tuple(src[i:i + n]))].append(i + n)

    def propose(self, tokens: list[int], k: int, position: int | None = None) -> list[int]:
        if k <= 0 or not tokens:
            return []
        pos = len(tokens) if position is None else position
        for n in range(min(self.max_n, len(tokens)), 0, -1):
            key = tuple(tokens[-n:])
            for si, src in enumerate(self.sources):
                hits = self._index.get((si, key))
                if hits:
                    at = min(hits, key=lambda j: abs(j - pos))
                    return src[at:at + k]
        return []
