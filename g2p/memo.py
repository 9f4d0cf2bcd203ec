"""Results by content: a bounded, least-recently-used map from a digest of the input's bytes.

An agent asks with the same history keyframes decision after decision (three in four repeat
in an evaluation), so what is computed from an image (its preprocessing for the model, its
PNG for an endpoint, the array a server decodes from that PNG) is computed once per image.
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict
from typing import Callable

import numpy as np


def digest(*parts) -> bytes:
    """A 128-bit digest of arrays, bytes and strings (by content) and small values (by repr):
    SHA-1 truncated, the fastest of hashlib's here (0.47 ms for a 320x262 canvas, blake2b 0.77);
    the keys live in one process's memory only."""
    h = hashlib.sha1()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p).data)
        elif isinstance(p, (bytes, str)):
            h.update(p.encode() if isinstance(p, str) else p)
        else:
            h.update(repr(p).encode())
        h.update(b"\0")
    return h.digest()[:16]


def array_key(a: np.ndarray) -> bytes:
    """An array's content key: its bytes, shape and dtype (an agent's frames, an endpoint's PNGs)."""
    return digest(a, a.shape, str(a.dtype))


class ByContent:
    """``memo(key, compute)``: ``compute()``'s result for ``key`` (a :func:`digest`), kept while
    the results held stay within ``max_bytes`` (as ``size(result)`` counts them)."""

    def __init__(self, size: Callable[[object], int], max_bytes: int = 64 << 20) -> None:
        self.size, self.max_bytes, self.bytes, self.items = size, max_bytes, 0, OrderedDict()
        self.hits = self.misses = 0

    def __call__(self, key: bytes, compute: Callable[[], object]):
        out = self.get(key)
        if out is None:
            out = compute()
            self.put(key, out)
        return out

    def get(self, key: bytes):
        """The result kept for ``key``, or ``None`` (counted as a miss): for callers that
        compute their misses together (one batched forward pass)."""
        if key in self.items:
            self.hits += 1
            self.items.move_to_end(key)
            return self.items[key]
        self.misses += 1
        return None

    def put(self, key: bytes, out) -> None:
        if key in self.items:
            self.bytes -= self.size(self.items.pop(key))
        self.items[key] = out
        self.bytes += self.size(out)
        while self.bytes > self.max_bytes and len(self.items) > 1:
            self.bytes -= self.size(self.items.popitem(last=False)[1])

    def clear(self) -> None:
        self.items.clear()
        self.bytes = 0
