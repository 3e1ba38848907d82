"""subsoil.threads: the blocks rows are shared in, and work run on them."""

import os
import threading

import pytest

from subsoil import threads


def test_cpus_is_the_process_affinity():
    assert threads.cpus() == len(os.sched_getaffinity(0))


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
    monkeypatch.setattr(threads, "cpus", lambda: 4)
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
