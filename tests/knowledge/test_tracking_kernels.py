"""The batched tracking pieces equal the per-env, numpy forms they replaced, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.envs.vector import make_vector_env
from kgm3po.knowledge.kernels import id_counts, id_counts_many, nn_distances, offset_candidates
from kgm3po.knowledge.perception import PointFusion
from kgm3po.knowledge.sources import _closure


def _numpy_candidates(fresh: np.ndarray, stored: np.ndarray, iterations: int):
    """The moved test's two translations as ``PointFusion._offset`` computed them with numpy calls."""
    icp = np.zeros(3)
    for _ in range(iterations):
        _, nn = nn_distances(fresh - icp, stored)
        icp = icp + np.median(fresh - icp - stored[nn], axis=0)
    lo, hi = stored.min(axis=0), stored.max(axis=0)
    flo, fhi = fresh.min(axis=0), fresh.max(axis=0)
    extents = np.r_[0.5 * (flo[:2] + fhi[:2] - lo[:2] - hi[:2]), fhi[2] - hi[2]]
    residual = [float(np.median(nn_distances(fresh - c, stored)[0])) for c in (icp, extents)]
    return icp, extents, residual, lo, hi, flo, fhi


@pytest.mark.parametrize("n_fresh,n_stored", [(3, 3), (4, 9), (7, 40), (12, 41)])
def test_offset_candidates_equal_the_numpy_form(n_fresh, n_stored):
    rng = np.random.default_rng(n_fresh * 100 + n_stored)
    stored = rng.uniform(-0.03, 0.03, (n_stored, 3)) + np.array([0.5, 0.1, 0.02])
    shift = np.array([0.02, -0.01, 0.0])
    fresh = stored[rng.integers(0, n_stored, n_fresh)] + shift + rng.normal(0, 0.002, (n_fresh, 3))
    icp, extents, r_icp, r_ext, lo, hi, flo, fhi = offset_candidates(fresh, stored, 3)
    ref = _numpy_candidates(fresh, stored, 3)
    for got, want in zip((icp, extents, lo, hi, flo, fhi), ref[:2] + ref[3:], strict=True):
        np.testing.assert_array_equal(got, want)
    assert [float(r_icp), float(r_ext)] == ref[2]


@pytest.mark.parametrize("n", [1, 2, 3])
def test_closure_equals_the_numpy_mean(n):
    rng = np.random.default_rng(n)
    ctrl, act = rng.uniform(0, 255, 6), rng.permutation(6)[:n]
    open_, closed = rng.uniform(0, 10, n), rng.uniform(200, 255, n)
    assert _closure(ctrl, act, open_, closed) == float(np.mean((ctrl[act] - open_) / (closed - open_)))


def test_batched_selection_equals_each_envs_own():
    """``_track_flags`` over a worker's envs (from ``id_counts_many``) flags what ``_select`` flags env by env,
    and ``gripper_opening`` is the numpy formula's value, after random steps of pick-cube."""
    venv = make_vector_env("pick-cube", "franka", num_envs=3, num_workers=0, obs_mode="camera+kg")
    try:
        venv.reset(seed=3)
        rng = np.random.default_rng(0)
        for _ in range(6):
            venv.step(rng.uniform(-1, 1, (3, 7)))
        envs = venv._local.envs
        sources = [env.kg.source for env in envs]
        views = [src.wrist_view(env.kg.last_frame) for src, env in zip(sources, envs, strict=True)]
        counts = id_counts_many(np.stack([v.segmentation.ravel() for v in views]))
        fusions, ids = [src.fusion for src in sources], [src.movable for src in sources]
        flags = PointFusion._track_flags(fusions, counts, ids)
        for e, (fusion, view) in enumerate(zip(fusions, views, strict=True)):
            own = id_counts(view.segmentation.ravel())
            np.testing.assert_array_equal(counts[e, : len(own)], own)
            assert not counts[e, len(own) :].any()
            _, want, thin, loose = fusion._select(view, ids[e])
            for got, ref in zip(flags, (want, thin, loose), strict=True):
                ref = np.zeros(len(own), bool) if ref is None else ref
                np.testing.assert_array_equal(got[e, : len(ref)], ref)
                assert not got[e, len(ref) :].any()
            sim = envs[e].sim
            q = float(sim.data.qpos[sim.grip_qadr].sum()) / len(sim.grip_qadr)
            robot = sim.scene.robot
            x = (q - robot.gripper_closed_qpos) / (robot.gripper_open_qpos - robot.gripper_closed_qpos)
            assert sim.gripper_opening() == min(max(x, 0.0), 1.0)
    finally:
        venv.close()
