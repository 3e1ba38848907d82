"""subsoil.threads: the blocks rows are shared in, and work run on them."""

import os
import threading

import pytest

from subsoil import threads


def test_cpus_is_the_process_affinity():
    assert threads.cpus() == len(os.sched_getaffinity(0))


def test_cpus_without_affinity_is_the_machines_count(monkeypatch):
    monkeypatch.delattr(os, "sched_getaffinity")  # not Linux
    monkeypatch.setattr(os, "cpu_count", lambda: 6)
    assert threads.cpus() == 6
    monkeypatch.setattr(os, "cpu_count", lambda: None)  # unknown: one
    assert threads.cpus() == 1


def test_a_share_caps_the_cpus_and_none_lifts_it(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)))
    try:
        threads.share(3)
        assert threads.cpus() == 3
        assert len(threads.row_blocks(10_000, 64)) == 3
        threads.share(20)  # a share above the affinity leaves the affinity
        assert threads.cpus() == 8
        threads.share(0)   # at least one
        assert threads.cpus() == 1
    finally:
        threads.share(None)
    assert threads.cpus() == 8


def test_field_blocks_share_the_cpus_with_their_transforms(monkeypatch):
    """Each block's inverse FFTs get the block's share of the CPUs, not all of them (no threads in threads)."""
    import numpy as np
    from scipy import fft

    from subsoil.plant import terrain
    from subsoil.plant.field import load_field
    from subsoil.sim.rng import field_generators

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(4)))
    seen = []
    irfft = fft.irfft

    def spy(*a, workers=None, **k):
        seen.append(workers)
        return irfft(*a, workers=workers, **k)

    monkeypatch.setattr(terrain.fft, "irfft", spy)
    gens = field_generators(3, 4 * terrain._FIELDS_PER_THREAD)
    terrain.realise_fields(load_field("field-b"), 2.0, gens)
    seen = [w for w in seen if w is not None]  # (the sinkage's smoothing takes scipy's default, one)
    assert seen and set(seen) == {1}  # four blocks on four CPUs: one FFT worker each
    seen.clear()
    terrain.realise_fields(load_field("field-b"), 2.0, gens[:terrain._FIELDS_PER_THREAD])
    assert set(seen) - {None} == {4}  # one block: the FFTs take every CPU
    # and the split does not change a field (fresh generators: a drawn one has moved on)
    np.testing.assert_array_equal(terrain.realise_fields(load_field("field-b"), 2.0, field_generators(3, 3)).soil,
                                  terrain.realise_fields(load_field("field-b"), 2.0, field_generators(3, len(gens))).soil[:3])


@pytest.mark.parametrize(("rows", "least", "most", "blocks"), [
    (1000, 64, 2, [(0, 500), (500, 1000)]),
    (127, 64, 2, [(0, 127)]),                    # not two threads' worth: one block
    (128, 64, 2, [(0, 64), (64, 128)]),
    (1001, 64, 3, [(0, 334), (334, 667), (667, 1001)]),
    (10, 64, 8, [(0, 10)]),
    (0, 64, 2, [(0, 0)]),                        # nothing to do is still one (empty) block
    (200, 10, 1, [(0, 200)]),
])
def test_row_blocks_cover_the_rows_in_order_with_sizes_within_one(rows, least, most, blocks):
    assert threads.row_blocks(rows, least, most) == blocks


def test_row_blocks_default_to_the_cpus(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(4)))
    assert len(threads.row_blocks(10_000, 64)) == 4
    assert len(threads.row_blocks(200, 64)) == 3  # 200 // 64 = 3 blocks of at least 64 rows


def test_on_threads_returns_in_block_order_one_thread_per_block():
    seen = []
    barrier = threading.Barrier(3, timeout=10)  # all three blocks must run at once to pass it

    def work(a, b):
        barrier.wait()
        seen.append(threading.get_ident())
        return (a, b)

    blocks = [(0, 3), (3, 6), (6, 9)]
    assert threads.on_threads(work, blocks) == blocks
    assert len(set(seen)) == 3


def test_one_block_runs_in_the_calling_thread():
    me = threading.get_ident()
    assert threads.on_threads(lambda a, b: threading.get_ident(), [(0, 5)]) == [me]


def test_a_blocks_exception_reaches_the_caller():
    def work(a, b):
        if a:
            raise ValueError(f"block {a}")
        return a

    with pytest.raises(ValueError, match="block 5"):
        threads.on_threads(work, [(0, 5), (5, 10)])


def test_run_tasks_keeps_the_names_and_runs_on_threads():
    barrier = threading.Barrier(2, timeout=10)

    def task(name):
        def run():
            barrier.wait()
            return name.upper()
        return run

    assert threads.run_tasks({"a": task("a"), "b": task("b")}, threads=2) == {"a": "A", "b": "B"}


def test_run_tasks_on_one_thread_runs_in_order_here():
    order = []
    tasks = {n: (lambda n=n: order.append(n) or threading.get_ident()) for n in "xyz"}
    out = threads.run_tasks(tasks, threads=1)
    assert order == ["x", "y", "z"] and set(out.values()) == {threading.get_ident()}


def test_map_on_keeps_the_items_order_on_fewer_threads_than_items():
    seen = set()

    def work(i):
        seen.add(threading.get_ident())
        return i * i

    assert threads.map_on(work, range(50), threads=3) == [i * i for i in range(50)]
    assert 1 <= len(seen) <= 3
    assert threads.map_on(work, [], threads=4) == []
