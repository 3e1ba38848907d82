"""Random numbers drawn per field, so a batch gives the numbers its fields give one by one.

Each simulated field has its own ``numpy.random.Generator`` (spawned from one seed). Code that draws
noise for the whole batch at once calls :class:`BatchRNG` like a Generator with ``size=(batch, ...)``;
row ``i`` always comes from field ``i``'s stream, drawn ahead in blocks so a call costs one slice.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BatchRNG", "field_generators"]


def field_generators(seed: int | None, runs: int) -> list[np.random.Generator]:
    """One independent generator per field, reproducible from ``seed`` (None: fresh entropy)."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(runs)]


class _Stream:
    """Per-field buffered draws of one distribution."""

    def __init__(self, gens: list[np.random.Generator], draw, block: int):
        self._gens, self._draw, self._block = gens, draw, block
        self._buf = np.empty((len(gens), 0))
        self._pos = 0

    def take(self, count: int) -> np.ndarray:
        if self._pos + count > self._buf.shape[1]:
            fresh = np.stack([self._draw(g, max(self._block, count)) for g in self._gens])
            self._buf = np.concatenate([self._buf[:, self._pos:], fresh], axis=1)
            self._pos = 0
        out = self._buf[:, self._pos:self._pos + count]
        self._pos += count
        return out


class BatchRNG:
    """Generator-like object whose draws of shape ``(batch, ...)`` are independent per field."""

    def __init__(self, generators: list[np.random.Generator], block: int = 4096):
        self.generators = generators
        self.batch = len(generators)
        self._normal = _Stream(generators, lambda g, n: g.standard_normal(n), block)
        self._uniform = _Stream(generators, lambda g, n: g.random(n), block)

    def _shape(self, size) -> tuple[int, ...]:
        if size is None:
            raise ValueError("BatchRNG draws need size=(batch, ...)")
        shape = (size,) if np.isscalar(size) else tuple(size)
        if shape[0] != self.batch:
            raise ValueError(f"BatchRNG draws need a leading batch axis of {self.batch}, got {shape}")
        return shape

    def _draw(self, stream: _Stream, size) -> np.ndarray:
        shape = self._shape(size)
        count = int(np.prod(shape[1:], dtype=int))
        return stream.take(count).reshape(shape)

    def standard_normal(self, size=None) -> np.ndarray:
        return self._draw(self._normal, size)

    def normal(self, loc=0.0, scale=1.0, size=None) -> np.ndarray:
        return loc + scale * self._draw(self._normal, size)

    def random(self, size=None) -> np.ndarray:
        return self._draw(self._uniform, size)

    def uniform(self, low=0.0, high=1.0, size=None) -> np.ndarray:
        return low + (high - low) * self._draw(self._uniform, size)
