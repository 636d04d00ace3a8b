"""Inspector: server-side time to load and send one scene (8 bricks, 4 views, 320x240) and the bytes sent.

Run with ``make bench`` (or ``pytest tests/benchmarks/test_inspector_bench.py --benchmark-enable``).
Targets (issue 5): under 300 ms and under 1 MB per scene. Figures: docs/inspector.md.
"""

from __future__ import annotations

import pytest

from tests.fixtures.rendered import make_dataset
from tests.fixtures.viser import free_port


@pytest.fixture(scope="module")
def bench_inspector(tmp_path_factory):
    from viewers.inspector import Inspector
    from viewers.loading import open_path

    ins = Inspector(open_path(make_dataset(tmp_path_factory.mktemp("bench") / "ds", n=2), run_model=False),
                    port=free_port(), verbose=False)
    yield ins
    ins.stop()


def scene_bytes(ins, index: int) -> int:
    """Bytes of every message queued while switching to scene ``index`` (viser's recording format:
    msgpack + raw binary buffers; the live wire additionally zstd-compresses the msgpack part)."""
    rec = ins.server._websock_server.get_message_serializer(filter=lambda m: True)
    ins.show(index)
    ins.server.flush()
    return len(rec.serialize())


def test_scene_switch_time(benchmark, bench_inspector):
    ins = bench_inspector
    benchmark.pedantic(lambda: ins.show(1 - ins.index), rounds=10, iterations=1, warmup_rounds=1)
    benchmark.extra_info["bytes_per_scene"] = scene_bytes(ins, 1 - ins.index)


def test_threshold_change_time(benchmark, bench_inspector):
    ins = bench_inspector
    vals = iter([0.3, 0.9] * 50)
    benchmark.pedantic(lambda: ins.set_threshold(next(vals)), rounds=10, iterations=1)


def test_bytes_per_scene_under_one_megabyte(bench_inspector):
    n = scene_bytes(bench_inspector, 1 - bench_inspector.index)
    print(f"bytes sent per scene: {n}")
    assert n < 1_000_000
