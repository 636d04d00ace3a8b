import math


from core_model.library import LEGO_PLATE_HEIGHT, load_library
from core_model.dataset import load_dataset


def _cells(lib, b):
    """Cells (i, j, k) of a brick recomputed from its stored pose only."""
    nx, ny = lib.shapes[b.shape].params["studs"]
    plates = lib.shapes[b.shape].params["plates"]
    turns = round(b.yaw / (math.pi / 2))
    assert abs(b.yaw - turns * math.pi / 2) < 1e-9, "yaw is a multiple of 90 degrees"
    a, c = (nx, ny) if turns % 2 == 0 else (ny, nx)
    x0, y0 = b.position[0] - a / 2, b.position[1] - c / 2
    z0 = b.position[2] / LEGO_PLATE_HEIGHT - plates / 2
    for v in (x0, y0, z0):
        assert abs(v - round(v)) < 1e-9, "on the stud grid and on a plate level"
    i0, j0, k0 = round(x0), round(y0), round(z0)
    assert k0 >= 0
    return {(i, j, k) for i in range(i0, i0 + a) for j in range(j0, j0 + c) for k in range(k0, k0 + plates)}, k0


def test_lego_validity(lego_ds):
    lib = load_library("lego")
    for scene in load_dataset(lego_ds):
        occupied: dict = {}
        expected_edges = set()
        for idx in scene.order:
            cells, k0 = _cells(lib, scene.bricks[idx])
            assert not (cells & occupied.keys()), "no overlap"
            below = {occupied[(i, j, k - 1)] for i, j, k in cells if k == k0 and (i, j, k - 1) in occupied}
            if idx != scene.order[0]:
                assert below, f"brick {idx} is connected by at least one stud"
            else:
                assert k0 == 0
            expected_edges |= {(s, idx) for s in below}
            for c in cells:
                occupied[c] = idx
        assert set(scene.edges) == expected_edges
