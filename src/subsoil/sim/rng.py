"""The package's random numbers: every stream named in one table, and per-field draws for a batch.

**Named streams** (:data:`STREAMS`). A run has one root seed (``--seed``, or fresh and printed); every
random stream it draws is a row of the table, derived from the root by numpy's ``SeedSequence``: the
entropy is the root seed followed by the row's ``words``, and the row's ``key`` is the spawn key below
it (what ``SeedSequence.spawn`` gives its children). :func:`generator` returns the stream of a name.
Two rows drawn by the same run never share (words, key), so their numbers are independent, and a
stream added later takes a new row: the numbers of the others stay as they were (a figure drawn on a
fixed seed does not move). Per-field rows add the field's index to the key's first number.

A field's generator must not spawn children of its own: the first child of field 0 is the wheel
calibration's key, where that stream was first put.

**Per-field draws.** Each simulated field has its own ``numpy.random.Generator`` (:func:`field_generators`).
Code that draws noise for the whole batch at once calls :class:`BatchRNG` like a Generator with
``size=(batch, ...)``; row ``i`` always comes from field ``i``'s stream, drawn ahead in blocks so a call
costs one slice.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from ..threads import on_threads, row_blocks

__all__ = ["BatchRNG", "Stream", "STREAMS", "sequence", "generator", "seed_of", "field_generators"]


@dataclass(frozen=True)
class Stream:
    """How a named stream is derived from a run's root seed.

    ``words``: entropy after the root seed (``SeedSequence([seed, *words])``; none: the seed alone);
    ``key``: the spawn key below that; ``per_field``: the field's index is added to ``key[0]``;
    ``run``: which kind of run draws it (streams of one kind must differ); ``note``: what it draws.
    """

    words: tuple[int, ...]
    key: tuple[int, ...]
    per_field: bool
    run: str
    note: str


#: Every random stream of the package, by name.
STREAMS = MappingProxyType({
    # a simulated pass of the twin (trial, design verification, subsoil run --backend sim, the rig)
    "field": Stream((), (0,), True, "twin", "a field of the batch: its surface, soil lines and the sensors' noise"),
    "wheel calibration": Stream((), (0, 0), False, "twin",
                                "the wheel sensor's LVDT calibration, once per machine whatever the batch"),
    "gnss": Stream((1,), (), False, "twin", "the simulated receiver's position noise"),
    "gnss altitude": Stream((1,), (0,), False, "twin",
                            "its altitude noise (below the positions' entropy: added after them, they kept theirs)"),
    "frame imu": Stream((2,), (), False, "twin", "the frame IMU's pitch and heave errors"),
    "estimator sensors": Stream((0x5E45,), (), False, "twin",
                                "a trial's errors of the sensors its estimator reads that the twin does not model "
                                "(hitch position, frame IMU, GNSS altitude)"),
    # the multisine experiment on the twin (identify --simulate, autotune --simulate)
    "identification noise": Stream((3,), (), False, "identification",
                                   "the measurement noise on the command and the tool height"),
    # the sensor comparison (subsoil sensors)
    "sensor comparison": Stream((), (), False, "sensors", "the comparison's fields and sensor noise, field after field"),
    # a simulated compaction survey (subsoil survey)
    "survey terrain": Stream((), (0,), False, "survey", "seed of the twin that drives every field's survey lines"),
    "survey truth": Stream((), (1, 0), True, "survey", "a field's true soil: bulk density, moisture, zones"),
    "survey loggers": Stream((), (1, 1), True, "survey",
                             "a field's logger noise: load cell, NIR moisture, GNSS positions, frame IMU"),
    "survey altitude": Stream((), (1, 2), True, "survey", "a field's GNSS altitude noise"),
})


def sequence(name: str, seed: int | None, field: int | None = None) -> np.random.SeedSequence:
    """The ``SeedSequence`` of stream ``name`` (a key of :data:`STREAMS`) under the root ``seed``
    (None: fresh entropy); ``field`` is the field's index of a per-field stream."""
    try:
        row = STREAMS[name]
    except KeyError:
        raise KeyError(f"no random stream {name!r} (streams: {', '.join(STREAMS)})") from None
    if row.per_field != (field is not None):
        raise ValueError(f"stream {name!r} {'needs a' if row.per_field else 'takes no'} field index")
    root = np.random.SeedSequence(seed).entropy
    key = (row.key[0] + field, *row.key[1:]) if row.per_field else row.key
    return np.random.SeedSequence([root, *row.words] if row.words else root, spawn_key=key)


def generator(name: str, seed: int | None, field: int | None = None) -> np.random.Generator:
    """The generator of stream ``name`` under the root ``seed`` (see :func:`sequence`)."""
    return np.random.default_rng(sequence(name, seed, field))


def seed_of(name: str, seed: int | None, field: int | None = None) -> int:
    """A whole-number seed drawn from stream ``name``: the root seed of a run nested in this one (the
    twin a survey drives) or of a library call that takes an int."""
    return int(sequence(name, seed, field).generate_state(1)[0])


def field_generators(seed: int | None, runs: int) -> list[np.random.Generator]:
    """One independent generator per field, reproducible from ``seed`` (None: fresh entropy, shared
    by the batch's fields)."""
    root = np.random.SeedSequence(seed).entropy
    return [generator("field", root, i) for i in range(runs)]


#: Fields a thread draws at least when a batch's draws are shared between threads.
_FIELDS_PER_THREAD = 64


def _fill_rows(fill, gens: list[np.random.Generator], out: np.ndarray) -> None:
    """``fill(gens[i], out[i])`` for every field; a large batch on threads, a block of fields each
    (every generator is drawn by one thread only, so the numbers are those of one thread)."""

    def rows(a: int, b: int) -> None:
        for i in range(a, b):
            fill(gens[i], out[i])

    on_threads(rows, row_blocks(len(gens), _FIELDS_PER_THREAD))


class _Stream:
    """Per-field buffered draws of one distribution."""

    def __init__(self, gens: list[np.random.Generator], fill, block: int):
        self._gens, self._fill, self._block = gens, fill, block
        self._buf = np.empty((len(gens), 0))
        self._pos = 0

    def take(self, count: int) -> np.ndarray:
        buf, start = self.span(count)
        return buf[:, start:start + count]

    def span(self, count: int) -> tuple[np.ndarray, int]:
        """The next ``count`` draws of every field where they lie: columns ``start .. start + count``
        of the returned (C-ordered) buffer, without a copy."""
        if self._pos + count > self._buf.shape[1]:
            # what is left, then each field's fresh draws written in place (no per-field temporaries)
            left = self._buf.shape[1] - self._pos
            buf = np.empty((len(self._gens), left + max(self._block, count)))
            buf[:, :left] = self._buf[:, self._pos:]
            _fill_rows(self._fill, self._gens, buf[:, left:])
            self._buf = buf
            self._pos = 0
        start = self._pos
        self._pos += count
        return self._buf, start


class BatchRNG:
    """Generator-like object whose draws of shape ``(batch, ...)`` are independent per field."""

    def __init__(self, generators: list[np.random.Generator], block: int = 4096):
        self.generators = generators
        self.batch = len(generators)
        self._normal = _Stream(generators, lambda g, out: g.standard_normal(out=out), block)
        self._uniform = _Stream(generators, lambda g, out: g.random(out=out), block)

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
