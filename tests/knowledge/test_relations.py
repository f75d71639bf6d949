"""Scene relations on hand-built scenes: every relation, its negative cases, transposes and incremental updates.

World = robot base frame: smaller x is nearer the robot ("in front"), +y is the robot's left, z up, table at z=0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from kgm3po.knowledge.boxes import Box
from kgm3po.knowledge.relations import (
    RELATIONS,
    RelationConfig,
    compute_relations,
    relation_index,
)

CFG = RelationConfig()
INVERSE = {"on": "under", "inside": "contains", "in_front_of": "behind", "left_of": "right_of", "near": "near"}
INVERSE.update({v: k for k, v in INVERSE.items()})
CUBE = 0.04


def edge_list(edges: np.ndarray, names: Sequence[str] | None = None) -> list[tuple[int, str, int]]:
    """Every True entry of ``edges[r, i, j]`` as ``(i, names[r], j)``, relation by relation, then by i and j.

    ``names`` are the relation names of the first axis (default ``RELATIONS``).
    """
    names = RELATIONS if names is None else tuple(names)
    if edges.ndim != 3 or edges.shape[0] != len(names):
        raise ValueError(f"edges must be [{len(names)}, n, n] for {len(names)} relation names, got {edges.shape}")
    return [(int(i), names[r], int(j)) for r, i, j in np.argwhere(edges)]


def table() -> Box:
    return Box(np.array([0.5, 0.0, -0.02]), np.array([0.8, 1.0, 0.04]))


def cube(x: float, y: float, z_bottom: float = 0.0, size: float = CUBE, yaw: float = 0.0) -> Box:
    return Box(np.array([x, y, z_bottom + size / 2]), np.full(3, size), yaw)


def bin_box() -> Box:
    """An open-top bin's outer box: 12.2 cm square, 5 cm tall, with a 4 mm floor."""
    return Box(np.array([0.5, 0.3, 0.025]), np.array([0.122, 0.122, 0.05]))


def relations(boxes: list[Box], containers=(), cfg: RelationConfig = CFG, **kw) -> set[tuple[int, str, int]]:
    flags = np.zeros(len(boxes), bool)
    flags[list(containers)] = True
    return set(edge_list(compute_relations(boxes, flags, cfg, **kw)))


def both(*edges: tuple[int, str, int]) -> set[tuple[int, str, int]]:
    """The edges together with their inverses (under for on, behind for in_front_of, ...)."""
    return {*edges, *((j, INVERSE[r], i) for i, r, j in edges)}


def test_cube_on_table():
    assert relations([cube(0.5, 0.0), table()]) == both((0, "on", 1), (0, "near", 1))


def test_cube_hovering_is_not_on():
    hover = cube(0.5, 0.0, z_bottom=0.05)  # a 5 cm gap
    assert relations([hover, table()]) == both((0, "near", 1))
    # ... unless the gap tolerance allows it
    assert relations([hover, table()], cfg=RelationConfig(on_max_gap=0.06)) == both((0, "on", 1), (0, "near", 1))


def test_small_interpenetration_is_on_but_deep_is_not():
    assert relations([cube(0.5, 0.0, z_bottom=-0.02), table()]) == both((0, "on", 1), (0, "near", 1))
    assert relations([cube(0.5, 0.0, z_bottom=-0.03), table()]) == both((0, "near", 1))


def test_stacked_cubes():
    boxes = [table(), cube(0.5, 0.0), cube(0.5, 0.0, z_bottom=CUBE)]
    # The top cube is on the bottom cube, not on the table (gap 4 cm); all three centres lie within 15 cm.
    want = both((1, "on", 0), (2, "on", 1), (1, "near", 0), (2, "near", 0), (2, "near", 1))
    assert relations(boxes) == want


def test_rotated_stack():
    # A cube turned by 45° on an unturned one: they share a regular octagon, 83 % of the upper footprint.
    boxes = [table(), cube(0.5, 0.0), cube(0.5, 0.0, z_bottom=CUBE, yaw=np.pi / 4)]
    want = both((1, "on", 0), (2, "on", 1), (1, "near", 0), (2, "near", 0), (2, "near", 1))
    assert relations(boxes) == want
    assert relations(boxes, cfg=RelationConfig(on_min_overlap=0.85)) == both(
        (1, "on", 0), (1, "near", 0), (2, "near", 0), (2, "near", 1)
    )


def test_overlap_threshold_of_on():
    # The upper cube shifted along x by 2.5 cm overlaps 37.5 % of its footprint (on), by 3 cm only 25 % (not on).
    support = cube(0.5, 0.0)
    on = relations([cube(0.525, 0.0, z_bottom=CUBE), support])
    assert on == both((0, "on", 1), (0, "near", 1))  # 2.5 cm ahead in x, but on excludes behind/in_front_of
    off = relations([cube(0.53, 0.0, z_bottom=CUBE), support])
    assert off == both((1, "in_front_of", 0), (0, "near", 1))
    assert relations([cube(0.53, 0.0, z_bottom=CUBE), support], cfg=RelationConfig(on_min_overlap=0.2)) == on


def test_cube_inside_bin():
    inner = cube(0.5, 0.3, z_bottom=0.004)
    assert relations([inner, bin_box()], containers=[1]) == both((0, "inside", 1), (0, "near", 1))
    # The same geometry without the container affordance: no inside (and the floor gap is too deep for on).
    assert relations([inner, bin_box()]) == both((0, "near", 1))
    # A cube is never inside a non-container, even the other way round.
    assert relations([inner, bin_box()], containers=[0]) == both((0, "near", 1))


def test_cube_half_inside_bin_is_not_inside():
    half_out = cube(0.5, 0.3, z_bottom=0.03)  # z 3..7 cm against a 5 cm rim: half its volume inside
    # (its bottom is 2 cm below the rim: within the interpenetration tolerance of on)
    assert relations([half_out, bin_box()], containers=[1]) == both((0, "on", 1), (0, "near", 1))
    relaxed = RelationConfig(inside_min_fraction=0.4)
    assert relations([half_out, bin_box()], containers=[1], cfg=relaxed) == both(
        (0, "on", 1), (0, "inside", 1), (0, "near", 1)
    )


def test_inside_and_overhead_exclude_directions():
    # 3 cm to the left of the bin's centre (still within its walls): in the bin, so not left of it ...
    inner = cube(0.5, 0.33, z_bottom=0.004)
    assert relations([inner, bin_box()], containers=[1]) == both((0, "inside", 1), (0, "near", 1))
    # ... and without the container flag its centre still lies over the bin's footprint: no direction either.
    assert relations([inner, bin_box()]) == both((0, "near", 1))
    # Beside the bin (centre off its footprint, 8 cm left of its wall) the direction appears.
    assert relations([cube(0.5, 0.44), bin_box()]) == both((0, "left_of", 1), (0, "near", 1))


def test_support_excludes_directions():
    # 20 cm nearer the robot and 20 cm left of the table's centre: on the table, not in front of / left of it.
    assert relations([cube(0.3, 0.2), table()]) == both((0, "on", 1))
    # Hovering at the same xy: above the table's footprint, so still no direction (and 29 cm apart: not near).
    assert relations([cube(0.3, 0.2, z_bottom=0.05), table()]) == set()
    # Off the table's footprint (x = 0.05 < 0.1), hovering: in front of it.
    assert relations([cube(0.05, 0.0, z_bottom=0.05), table()]) == both((0, "in_front_of", 1))


def test_in_front_of_and_behind():
    near_robot, far = cube(0.4, 0.0), cube(0.5, 0.0)
    assert relations([near_robot, far]) == both((0, "in_front_of", 1), (0, "near", 1))
    assert relations([far, near_robot]) == both((1, "in_front_of", 0), (0, "near", 1))
    # Offset sideways by 5 cm the y extents no longer overlap (no lateral overlap): neither in front nor left.
    assert relations([near_robot, cube(0.5, 0.05)]) == both((0, "near", 1))
    # Offset by 3 cm they still overlap laterally by 1 cm: in front; not right of it, as the x extents do not meet.
    assert relations([near_robot, cube(0.5, 0.03)]) == both((0, "in_front_of", 1), (0, "near", 1))
    # 1.5 cm apart in x: within the separation threshold (and over each other's footprint) ...
    assert relations([near_robot, cube(0.415, 0.0, z_bottom=0.1)]) == both((0, "near", 1))
    # ... two 1 cm thin plates 1.5 cm apart are off each other's footprints, yet within the threshold ...
    plates = [Box(np.array([x, 0.0, 0.02]), np.array([0.01, 0.04, 0.04])) for x in (0.4, 0.415)]
    assert relations(plates) == both((0, "near", 1))
    # ... which a smaller threshold accepts.
    relaxed = RelationConfig(front_min_separation=0.01)
    assert relations(plates, cfg=relaxed) == both((0, "in_front_of", 1), (0, "near", 1))


def test_left_of_and_right_of():
    left, right = cube(0.5, 0.1), cube(0.5, 0.0)
    assert relations([left, right]) == both((0, "left_of", 1), (0, "near", 1))
    # Offset in x by 5 cm the x extents no longer overlap.
    assert relations([left, cube(0.55, 0.0)]) == both((0, "near", 1))
    # 1.5 cm apart in y is within the separation threshold.
    assert relations([left, cube(0.5, 0.085, z_bottom=0.1)]) == both((0, "near", 1))


def test_near_threshold():
    assert relations([cube(0.5, 0.0), cube(0.5, 0.149)]) == both((0, "right_of", 1), (0, "near", 1))
    assert relations([cube(0.5, 0.0), cube(0.5, 0.151)]) == both((0, "right_of", 1))
    wide = RelationConfig(near_max_distance=0.2)
    assert relations([cube(0.5, 0.0), cube(0.5, 0.151)], cfg=wide) == both((0, "right_of", 1), (0, "near", 1))


def test_rotated_support_uses_the_true_footprint():
    # A 45° cube on a 45° plank: the axis-aligned bounds overlap well, the rotated footprints barely.
    plank = Box(np.array([0.5, 0.0, 0.01]), np.array([0.4, 0.02, 0.02]), np.pi / 4)
    beside = cube(0.5 + 0.03, -0.03, z_bottom=0.02)
    assert (0, "on", 1) not in relations([beside, plank])
    assert (0, "on", 1) in relations([cube(0.5, 0.0, z_bottom=0.02, size=0.02, yaw=np.pi / 4), plank])


def random_scene(seed: int, n: int = 12) -> tuple[list[Box], np.ndarray]:
    """A table, a bin (a container), cubes on the table, stacked and in the bin."""
    rng = np.random.default_rng(seed)
    boxes = [table(), bin_box()]
    while len(boxes) < n:
        kind = rng.integers(3)
        size = rng.uniform(0.03, 0.05)
        if kind == 0:
            boxes.append(cube(*rng.uniform([0.3, -0.2], [0.7, 0.2]), size=size, yaw=rng.uniform(-1, 1)))
        elif kind == 1:
            base = boxes[rng.integers(len(boxes))]
            x, y = base.centre[:2] + rng.uniform(-0.015, 0.015, 2)
            boxes.append(cube(x, y, z_bottom=base.z_range[1], size=size))
        else:
            boxes.append(cube(*(np.array([0.5, 0.3]) + rng.uniform(-0.02, 0.02, 2)), z_bottom=0.004, size=size))
    containers = np.zeros(n, bool)
    containers[1] = True
    return boxes, containers


@pytest.mark.parametrize("seed", range(5))
def test_structure(seed):
    boxes, containers = random_scene(seed)
    e = compute_relations(boxes, containers, CFG, n_max=16)
    assert e.shape == (len(RELATIONS), 16, 16) and e.dtype == np.bool_
    r = {name: e[relation_index(name)] for name in RELATIONS}
    np.testing.assert_array_equal(r["under"], r["on"].T)
    np.testing.assert_array_equal(r["contains"], r["inside"].T)
    np.testing.assert_array_equal(r["behind"], r["in_front_of"].T)
    np.testing.assert_array_equal(r["right_of"], r["left_of"].T)
    np.testing.assert_array_equal(r["near"], r["near"].T)
    assert not e[:, np.arange(16), np.arange(16)].any()  # no self edges
    assert not e[:, 12:, :].any() and not e[:, :, 12:].any()  # padding slots
    support = r["on"] | r["under"] | r["inside"] | r["contains"]
    directional = r["in_front_of"] | r["behind"] | r["left_of"] | r["right_of"]
    assert not (support & directional).any()
    assert not r["contains"][[i for i in range(16) if i != 1]].any()  # only the bin contains things
    assert r["on"].any() and r["inside"].any() and directional.any() and r["near"].any()


def test_out_and_padding_are_overwritten():
    boxes, containers = random_scene(0)
    out = np.ones((len(RELATIONS), 16, 16), bool)
    got = compute_relations(boxes, containers, CFG, n_max=16, out=out)
    assert got is out
    np.testing.assert_array_equal(out, compute_relations(boxes, containers, CFG, n_max=16))
    assert not out[:, 12:].any()


@pytest.mark.parametrize("seed", range(4))
def test_incremental_rows_match_a_full_recompute(seed):
    boxes, containers = random_scene(seed)
    before = compute_relations(boxes, containers, CFG, n_max=16)
    moved = list(boxes)
    k = 5
    moved[k] = cube(*boxes[2].centre[:2], z_bottom=boxes[2].z_range[1])  # put cube k on top of cube 2
    want = compute_relations(moved, containers, CFG, n_max=16)
    assert (want != before).any()
    assert want[relation_index("on"), k, 2]
    out = before.copy()
    got = compute_relations(moved, containers, CFG, n_max=16, rows=np.array([k]), out=out)
    assert got is out
    np.testing.assert_array_equal(out, want)


def test_incremental_rows_leave_other_edges_alone():
    boxes, containers = random_scene(1)
    out = np.ones((len(RELATIONS), 16, 16), bool)  # stale everywhere
    compute_relations(boxes, containers, CFG, n_max=16, rows=np.array([3, 14]), out=out)
    full = compute_relations(boxes, containers, CFG, n_max=16)
    touched = np.zeros((16, 16), bool)
    touched[[3, 14], :] = True
    touched[:, [3, 14]] = True
    np.testing.assert_array_equal(out[:, touched], full[:, touched])
    assert out[:, ~touched].all()
    assert not out[:, 14].any() and not out[:, :, 14].any()  # a padding row in rows is cleared
    before = out.copy()
    compute_relations(boxes, containers, CFG, n_max=16, rows=np.array([], dtype=int), out=out)
    np.testing.assert_array_equal(out, before)


def test_bad_arguments():
    boxes = [cube(0.5, 0.0), table()]
    flags = np.zeros(2, bool)
    with pytest.raises(ValueError, match="n_max"):
        compute_relations(boxes, flags, CFG, n_max=1)
    with pytest.raises(ValueError, match="needs out"):
        compute_relations(boxes, flags, CFG, rows=np.array([0]))
    with pytest.raises(ValueError, match="shape"):
        compute_relations(boxes, flags, CFG, n_max=4, out=np.zeros((len(RELATIONS), 3, 3), bool))
    with pytest.raises(ValueError, match="rows"):
        compute_relations(boxes, flags, CFG, rows=np.array([5]), out=np.zeros((len(RELATIONS), 2, 2), bool))
    assert compute_relations([], np.zeros(0, bool), CFG, n_max=3).shape == (len(RELATIONS), 3, 3)


def test_relation_names():
    assert RELATIONS == ("on", "under", "inside", "contains", "in_front_of", "behind", "left_of", "right_of", "near")
    assert relation_index("near") == 8 and relation_index("on") == 0
    with pytest.raises(ValueError, match="valid: on, under, inside"):
        relation_index("above")
    edges = np.zeros((len(RELATIONS), 3, 3), bool)
    edges[relation_index("behind"), 2, 0] = edges[0, 1, 2] = True
    assert edge_list(edges) == [(1, "on", 2), (2, "behind", 0)]
    assert edge_list(edges[:2], names=["a", "b"]) == [(1, "a", 2)]
    with pytest.raises(ValueError, match="relation names"):
        edge_list(edges, names=["a"])
