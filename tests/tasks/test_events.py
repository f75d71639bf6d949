"""Domain randomisation: named terms by mode, presets, scale, determinism, nominal values restored."""

from __future__ import annotations

import numpy as np
import pytest

from kgm3po.envs import make_env
from kgm3po.tasks.events import EVENT_MODES, EventTerm, default_terms, preset_terms


def test_default_preset_covers_every_kind_and_mode():
    names = {t.name for t in default_terms()}
    assert names == {
        "object_mass",
        "object_friction",
        "push",
        "colours",
        "lighting",
        "camera_pose",
        "camera_intrinsics",
        "rgb_noise",
        "depth_noise",
    }
    assert {t.mode for t in default_terms()} == set(EVENT_MODES)
    assert preset_terms("none") == []
    with pytest.raises(ValueError, match="valid presets: none, default"):
        preset_terms("extreme")


def test_bad_mode_is_rejected():
    with pytest.raises(ValueError, match="valid modes"):
        EventTerm("x", lambda ctx, p: None, "sometimes")


def test_default_randomisation_changes_the_scene_and_none_does_not():
    clean = make_env("pick-cube", "franka", obs_mode="camera", randomisation="none")
    rand = make_env("pick-cube", "franka", obs_mode="camera", randomisation="default")
    m0 = clean.sim.model
    obs_c, _ = clean.reset(seed=3)
    obs_r, _ = rand.reset(seed=3)
    m1 = rand.sim.model
    cube = rand.task.cube_bodies[0]
    assert m1.body_mass[cube] != m0.body_mass[cube]
    assert not np.array_equal(m1.light_diffuse, m0.light_diffuse)
    assert not np.array_equal(m1.cam_fovy, m0.cam_fovy)
    assert not np.array_equal(obs_c["rgb"], obs_r["rgb"])
    # same layout: randomisation never touches the task's own draws
    np.testing.assert_array_equal(clean.sim.data.qpos, rand.sim.data.qpos)


def test_reset_terms_redraw_from_nominal_without_drift():
    env = make_env("open-cabinet", "ur5e", obs_mode="state")
    fovy0 = env.sim.model.cam_fovy.copy()
    draws = []
    for seed in range(40):
        env.reset(seed=seed)
        draws.append(env.sim.model.cam_fovy.copy())
    draws = np.array(draws)
    assert np.all(np.abs(draws - fovy0) <= 1.5 + 1e-9)  # within range of the nominal, never compounding


def test_scale_zero_is_clean():
    env = make_env("pick-cube", "franka", obs_mode="camera")
    env.events.scale = 0.0
    clean = make_env("pick-cube", "franka", obs_mode="camera", randomisation="none")
    a, _ = env.reset(seed=1)
    b, _ = clean.reset(seed=1)
    np.testing.assert_array_equal(a["rgb"], b["rgb"])


def test_pushes_move_objects():
    term = EventTerm("push", default_terms()[2].fn, "interval", {"prob": 1.0, "force": 3.0})
    env = make_env("pick-cube", "franka", obs_mode="state", randomisation=[term])
    env.reset(seed=0)
    before = np.array([env.sim.data.xpos[b].copy() for b in env.task.cube_bodies])
    for _ in range(3):
        env.step(np.r_[0, 0, 1.0, 0, 0, 0, -1])
    after = np.array([env.sim.data.xpos[b] for b in env.task.cube_bodies])
    assert np.max(np.linalg.norm(after - before, axis=1)) > 0.005


def test_depth_noise_term():
    env = make_env("pick-cube", "franka", obs_mode="state")
    env.reset(seed=0)
    depth = np.full((8, 8), 0.5, np.float32)
    noisy = env.events.observe("depth", depth)
    assert noisy.dtype == np.float32 and 0.0005 < np.std(noisy - depth) < 0.02


def test_tasks_configure_their_own_terms():
    env = make_env("open-cabinet", "franka", obs_mode="state")
    names = {t.name for t in env.events.terms}
    assert "push" not in names and "drawer_slide" in names
    dof = env.sim.model.jnt_dofadr[env.sim.model.joint("drawer_slide").id]
    draws = set()
    for seed in range(5):
        env.reset(seed=seed)
        draws.add(round(float(env.sim.model.dof_damping[dof]), 6))
    assert len(draws) == 5 and all(4.0 * 0.7 - 1e-9 <= d <= 4.0 * 1.3 + 1e-9 for d in draws)
