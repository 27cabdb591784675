"""AV-ALOHA tasks: env contract, stage rules (pure and on constructed states), seeding, experts."""

from __future__ import annotations

import inspect
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import vita_bench  # noqa: E402,F401
from vita_bench.envs import get_task, make_expert  # noqa: E402
from vita_bench.envs.av_aloha import model as mdl  # noqa: E402
from vita_bench.envs.av_aloha.env import (  # noqa: E402
    ARM,
    CAMERA,
    GRIPPER,
    CubeTransferEnv,
    HookPackageEnv,
    PourTestTubeEnv,
    SlotInsertionEnv,
    ThreadNeedleEnv,
    rest_action,
)
from vita_bench.envs.av_aloha.expert import ARM_IK, HORIZONTAL_LEFT, HORIZONTAL_RIGHT, TOP_DOWN  # noqa: E402
from vita_bench.envs.av_aloha.rules import (  # noqa: E402
    boxes_overlap,
    cube_transfer_stage,
    hook_package_stage,
    pour_test_tube_stage,
    slot_insertion_stage,
    sphere_box_overlap,
    thread_needle_stage,
)
from vita_bench.envs.av_aloha.tasks import TASKS as TASK_DEFS  # noqa: E402
from vita_bench.envs.ik import SiteIK  # noqa: E402

PAPER_DEMOS = {"CubeTransfer": 200, "SlotInsertion": 100, "HookPackage": 100, "PourTestTube": 100,
               "ThreadNeedle": 200}
MAX_STAGE = {"CubeTransfer": 4, "SlotInsertion": 4, "HookPackage": 4, "PourTestTube": 3, "ThreadNeedle": 5}
TASKS = list(PAPER_DEMOS)
SMALL = (48, 64)


# -- registration and contract ---------------------------------------------------------------
@pytest.mark.parametrize("name", TASKS)
def test_spec(name):
    spec = get_task(name)
    assert spec.family == "av_aloha"
    assert spec.action_dim == spec.state_dim == 21
    assert spec.max_episode_steps == 125
    assert spec.fps == pytest.approx(25 / 3)
    assert spec.camera == "zed_cam_left" and spec.image_size == (240, 320)
    assert spec.paper_demos == PAPER_DEMOS[name]
    env = gym.make(spec.gym_id, render_pixels=False)
    assert env.unwrapped.task.max_stage == MAX_STAGE[name] and env.unwrapped.task.name == name
    assert env.observation_space["environment_state"].shape == (spec.env_state_dim,)
    env.close()


@pytest.mark.parametrize("name", TASKS)
def test_check_env_pixels(name):
    env = gym.make(get_task(name).gym_id, image_size=SMALL, render_mode="rgb_array")
    try:
        check_env(env.unwrapped, skip_render_check=False)
        obs, info = env.reset(seed=0)
        assert obs["pixels"]["zed_cam_left"].shape == (*SMALL, 3)
        assert obs["pixels"]["zed_cam_left"].dtype == np.uint8
        assert obs["pixels"]["zed_cam_left"].std() > 1.0  # not a blank frame
        assert env.render().shape == (*SMALL, 3)
        assert obs["agent_pos"].shape == (21,) and obs["agent_pos"].dtype == np.float32
        assert obs["environment_state"].shape == (get_task(name).env_state_dim,)
        assert set(info) >= {"is_success", "stage", "max_reward"}
    finally:
        env.close()


@pytest.mark.parametrize("name", TASKS)
def test_check_env_state_only(name):
    env = gym.make(get_task(name).gym_id, render_pixels=False)
    try:
        check_env(env.unwrapped)
        obs, _ = env.reset(seed=1)
        assert "pixels" not in obs
        assert env.unwrapped._renderer is None  # nothing rendered
    finally:
        env.close()


@pytest.mark.parametrize("task", list(TASK_DEFS.values()), ids=list(TASK_DEFS))
def test_task_definition_is_consistent(task):
    """Every fact names existing geoms, and the rule takes exactly the facts and sticky flags."""
    env = gym.make(get_task(task.name).gym_id, render_pixels=False).unwrapped
    for name, fact in task.facts.items():
        for selector in vars(fact).values():
            assert env.geom_group(selector).any(), (name, selector)
    params = set(inspect.signature(task.rule).parameters)
    assert params == set(task.facts) | set(task.sticky)
    placed = [j for p in task.placements for j in p.joints]
    assert sorted(placed) == sorted(task.object_joints)
    env.reset(seed=0)
    assert env.flags == {f: False for f in task.sticky}
    env.close()


def test_geom_group_selectors():
    env = CubeTransferEnv(render_pixels=False)
    names = np.array(env.geom_names)
    assert list(names[env.geom_group("cube")]) == ["cube"]
    left = names[env.geom_group("left*")]
    assert {"left_left_finger", "left_right_finger"} <= set(left) and all(n.startswith("left") for n in left)
    assert not env.geom_group("nothing").any()
    env.close()


def test_multiple_cameras_and_bad_camera():
    env = CubeTransferEnv(image_size=SMALL, cameras=("zed_cam_left", "overhead_cam", "wrist_cam_left"))
    obs, _ = env.reset(seed=0)
    assert set(obs["pixels"]) == {"zed_cam_left", "overhead_cam", "wrist_cam_left"}
    env.close()
    with pytest.raises(ValueError, match="valid cameras"):
        CubeTransferEnv(render_pixels=False, cameras=("nope",))


def test_rest_state_and_gripper_mapping():
    env = CubeTransferEnv(render_pixels=False)
    obs, info = env.reset(seed=0)
    s = obs["agent_pos"]
    np.testing.assert_allclose(s[ARM["left"]], mdl.LEFT_POSE, atol=1e-6)
    np.testing.assert_allclose(s[CAMERA], mdl.MIDDLE_POSE, atol=1e-6)
    assert s[GRIPPER["left"]] == pytest.approx(1.0) and s[GRIPPER["right"]] == pytest.approx(1.0)
    assert info["stage"] == 0 and not info["is_success"] and info["max_reward"] == 4
    u = env.action_to_ctrl(rest_action() * 0 + 0.5)
    assert u[6] == pytest.approx(0.002 + 0.035 * 0.5)
    assert env.n_ctrl == 3 and CubeTransferEnv(render_pixels=False, fps=25).n_ctrl == 1
    # closing the right gripper on nothing: fingers meet at ~0.17
    a = rest_action()
    a[13] = 0.0
    for _ in range(4):
        obs, *_ = env.step(a)
    assert 0.1 < obs["agent_pos"][13] < 0.25 and obs["agent_pos"][6] > 0.95
    env.close()


@pytest.mark.parametrize(
    "cls", [CubeTransferEnv, ThreadNeedleEnv, SlotInsertionEnv, HookPackageEnv, PourTestTubeEnv]
)
def test_seed_fixes_layout(cls):
    env = cls(render_pixels=False)
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7)
    c, _ = env.reset(seed=8)
    np.testing.assert_array_equal(a["environment_state"], b["environment_state"])
    assert not np.allclose(a["environment_state"], c["environment_state"])
    env.close()


def test_placement_ranges():
    env = ThreadNeedleEnv(render_pixels=False)
    for s in range(20):
        e = env.reset(seed=s)[0]["environment_state"]
        assert 0.15 <= e[0] <= 0.2 and -0.025 <= e[1] <= 0.1
        assert -0.025 <= e[7] <= 0.025 and -0.025 <= e[8] <= 0.1
    env.close()
    env = CubeTransferEnv(render_pixels=False)
    for s in range(20):
        e = env.reset(seed=s)[0]["environment_state"]
        assert -0.05 <= e[0] <= 0.05 and 0.05 <= e[1] <= 0.15
    env.close()


# -- stage rules as pure functions ------------------------------------------------------------
def test_cube_transfer_rule_sequence():
    g = False
    assert cube_transfer_stage(False, False, True, g) == (0, False)
    assert cube_transfer_stage(True, False, True, g) == (1, False)
    s, g = cube_transfer_stage(True, False, False, g)
    assert (s, g) == (2, True)
    assert cube_transfer_stage(True, True, False, g) == (3, True)
    assert cube_transfer_stage(False, True, False, g) == (4, True)
    # without the right-arm lift first, the left-only hold is not a transfer
    assert cube_transfer_stage(False, True, False, False) == (0, False)
    assert cube_transfer_stage(True, True, False, False)[0] == 1
    # dropped on the table: back to 0
    assert cube_transfer_stage(False, False, True, True) == (0, True)


def test_thread_needle_rule_sequence():
    t = False
    assert thread_needle_stage(True, False, True, False, False, False, t) == (1, False)
    assert thread_needle_stage(True, False, False, False, False, False, t) == (2, False)
    assert thread_needle_stage(True, False, False, True, False, True, t) == (3, False)
    s, t = thread_needle_stage(True, False, False, False, True, True, t)
    assert (s, t) == (4, True)
    # threaded is sticky; stage 5 needs left only, off the table, out of the wall
    assert thread_needle_stage(True, True, False, False, False, True, t) == (4, True)
    assert thread_needle_stage(False, True, False, False, False, True, t) == (4, True)
    assert thread_needle_stage(False, True, True, False, False, False, t) == (4, True)
    assert thread_needle_stage(False, True, False, False, False, False, t) == (5, True)
    assert thread_needle_stage(False, True, False, False, False, False, False) == (0, False)


def test_boxes_overlap():
    eye = np.eye(3)
    assert boxes_overlap([0, 0, 0], eye, [0.05, 0.01, 0.01], [0.055, 0, 0], eye, [0.01, 0.01, 0.01])
    assert not boxes_overlap([0, 0, 0], eye, [0.05, 0.01, 0.01], [0.065, 0, 0], eye, [0.01, 0.01, 0.01])
    c, s = np.cos(0.7), np.sin(0.7)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert boxes_overlap([0, 0, 0], rz, [0.05, 0.01, 0.01], [0.03, 0.03, 0], eye, [0.01, 0.01, 0.01])
    assert not boxes_overlap([0, 0, 0], rz, [0.05, 0.01, 0.01], [0.03, -0.03, 0], eye, [0.01, 0.01, 0.01])


# -- stage rules on constructed physical states ------------------------------------------------
def _set_qpos(env, index, values):
    """Write ``values`` at the qpos ``index`` through the environment's ``set_state``."""
    qpos = env.data.qpos.copy()
    qpos[index] = values
    env.set_state(qpos)


def _place_arm(env, side, pos, R, opening):
    """Put ``side``'s TCP at (pos, R) by IK with fingers at slide position ``opening``."""
    ik = SiteIK(env.model, [f"{side}_{j}" for j in mdl.ARM_JOINT_NAMES], f"{side}_gripper")
    q = ik.solve(np.array(mdl.LEFT_POSE), np.asarray(pos, float), R, iters=200, **ARM_IK)
    p, _ = ik.fk(q)
    assert np.linalg.norm(p - pos) < 1e-3
    _set_qpos(env, env.arm_qadr[side], q)
    _set_qpos(env, env.finger_qadr[side], opening)


def _set_free(env, joint, pos):
    a = env.model.joint(joint).qposadr[0]
    _set_qpos(env, slice(a, a + 7), [*pos, 1, 0, 0, 0])


def _park_arm(env, side):
    """Swing an arm away from the centre of the table."""
    _set_qpos(env, env.arm_qadr[side], (0.0, -0.6, 0.3, 0.0, 0.0, 0.0))


SQUEEZE = lambda half: half + mdl.FINGER_TOUCH_Q - 0.001  # noqa: E731  (1 mm into the object)


def test_cube_stage_constructed_states():
    env = CubeTransferEnv(render_pixels=False)
    env.reset(seed=0)
    c = np.array([0.0, 0.08, 0.18])  # cube centre in the air
    _set_free(env, "cube_joint", c - [0, 0, 0.02])
    # held by the left gripper only (horizontal, pads 6 mm below the centre)
    _park_arm(env, "right")
    _place_arm(env, "left", c + [-0.003, 0, -0.006], HORIZONTAL_LEFT, SQUEEZE(0.015))
    f = env.contact_facts()
    assert f == {"touch_right": False, "touch_left": True, "on_table": False}
    env.flags["grasped_right"] = True
    assert env.compute_stage() == 4
    env.flags["grasped_right"] = False
    assert env.compute_stage() == 0
    # held by both: the right gripper top-down on the upper part of the cube
    _place_arm(env, "right", c + [0, 0, 0.018], TOP_DOWN["right"], SQUEEZE(0.015))
    f = env.contact_facts()
    assert f == {"touch_right": True, "touch_left": True, "on_table": False}
    env.flags["grasped_right"] = True
    assert env.compute_stage() == 3
    # on the table, touched by the right only
    _park_arm(env, "left")
    _set_free(env, "cube_joint", [c[0], c[1], -0.0009 - 0.005 - 0.0005])
    _place_arm(env, "right", [c[0], c[1], 0.033], TOP_DOWN["right"], SQUEEZE(0.015))
    assert env.contact_facts() == {"touch_right": True, "touch_left": False, "on_table": True}
    assert env.compute_stage() == 1
    env.close()


def test_needle_stage_constructed_states():
    env = ThreadNeedleEnv(render_pixels=False)
    env.reset(seed=0)
    _set_free(env, "wall_joint", [0.0, 0.05, 0.0])
    _park_arm(env, "right")
    hole = env.data.geom("pin-wall").xpos.copy()
    # needle centred in the hole (tiny offset), held at its left end by the left gripper only
    n = hole + [0.002, 0.0005, 0.0]
    _set_free(env, "needle_joint", n - [0, 0, 0.01])
    _place_arm(env, "left", n + [-0.038, 0, 0.012], TOP_DOWN["left"], SQUEEZE(0.01))
    f = env.contact_facts()
    assert f["touch_left"] and not f["touch_right"] and not f["on_table"]
    assert f["pin_overlap"] and f["in_wall"]
    assert not env.flags["threaded"]
    assert env.compute_stage() == 4 and env.flags["threaded"]
    # pulled out to the left (|dx| > 6 cm), still held by the left only -> success stage
    n2 = hole + [-0.075, 0.0005, 0.0]
    _set_free(env, "needle_joint", n2 - [0, 0, 0.01])
    _place_arm(env, "left", n2 + [-0.038, 0, 0.012], TOP_DOWN["left"], SQUEEZE(0.01))
    f = env.contact_facts()
    assert f["touch_left"] and not f["in_wall"] and not f["pin_overlap"]
    assert env.compute_stage() == 5
    # the same pose without having been threaded is not a success
    env.flags["threaded"] = False
    assert env.compute_stage() == 0
    # 4 cm out: still in the wall region
    env.flags["threaded"] = True
    n3 = hole + [-0.04, 0.0005, 0.0]
    _set_free(env, "needle_joint", n3 - [0, 0, 0.01])
    _place_arm(env, "left", n3 + [-0.038, 0, 0.012], TOP_DOWN["left"], SQUEEZE(0.01))
    assert env.contact_facts()["in_wall"] and env.compute_stage() == 4
    env.close()


def test_issue5_placement_ranges():
    env = SlotInsertionEnv(render_pixels=False)
    for s in range(10):
        e = env.reset(seed=s)[0]["environment_state"]  # stick, slot
        assert -0.08 <= e[0] <= 0.08 and -0.10 <= e[1] <= 0.0
        assert -0.05 <= e[7] <= 0.05 and 0.10 <= e[8] <= 0.15
    env.close()
    env = HookPackageEnv(render_pixels=False)
    for s in range(10):
        e = env.reset(seed=s)[0]["environment_state"]  # package, hook
        assert -0.1 <= e[0] <= 0.1 and 0.0 <= e[1] <= 0.15
        assert -0.1 <= e[7] <= 0.1 and e[8] == pytest.approx(0.3) and 0.2 <= e[9] <= 0.3
    env.close()
    env = PourTestTubeEnv(render_pixels=False)
    for s in range(10):
        e = env.reset(seed=s)[0]["environment_state"]  # ball, tube1, tube2
        np.testing.assert_allclose(e[0:2], e[7:9])
        assert 0.05 <= e[7] <= 0.1 and -0.05 <= e[8] <= 0.05
        assert -0.1 <= e[14] <= -0.05 and -0.05 <= e[15] <= 0.05
    env.close()


def test_issue5_rules():
    assert slot_insertion_stage(True, False, True, False, False) == 0
    assert slot_insertion_stage(True, True, True, False, False) == 1
    assert slot_insertion_stage(True, True, False, False, False) == 2
    assert slot_insertion_stage(True, True, False, True, False) == 3
    assert slot_insertion_stage(False, False, True, True, True) == 4  # the pin alone decides
    assert hook_package_stage(True, True, True, False, False) == 1
    assert hook_package_stage(True, True, False, False, False) == 2
    assert hook_package_stage(False, False, False, True, False) == 3
    assert hook_package_stage(False, False, True, True, False) == 0
    assert hook_package_stage(False, False, False, False, True) == 4
    assert pour_test_tube_stage(True, False, False, False, False) == 0
    assert pour_test_tube_stage(True, True, True, False, False) == 1
    assert pour_test_tube_stage(True, True, False, False, False) == 2
    assert pour_test_tube_stage(False, False, True, True, True) == 3
    assert sphere_box_overlap([0, 0, 0.044], 0.005, [0, 0, 0], np.eye(3), [0.01, 0.01, 0.04])
    assert not sphere_box_overlap([0, 0, 0.046], 0.005, [0, 0, 0], np.eye(3), [0.01, 0.01, 0.04])


def test_slot_stage_constructed_states():
    env = SlotInsertionEnv(render_pixels=False)
    env.reset(seed=0)
    _set_free(env, "slot_joint", [0.0, 0.12, 0.0])
    slot = env.data.geom("pin-slot").xpos.copy()
    # stick held in the air by both grippers near its ends
    st = np.array([0.0, -0.05, 0.08])
    _set_free(env, "stick_joint", st - [0, 0, 0.02])
    _place_arm(env, "left", st + [-0.13, 0, 0.016], TOP_DOWN["left"], SQUEEZE(0.013))
    _place_arm(env, "right", st + [0.13, 0, 0.016], TOP_DOWN["right"], SQUEEZE(0.013))
    f = env.contact_facts()
    assert f["touch_left"] and f["touch_right"] and not f["on_table"] and not f["pin_overlap"]
    assert env.compute_stage() == 2
    # stick lying in the channel: inserted
    _park_arm(env, "left")
    _park_arm(env, "right")
    _set_free(env, "stick_joint", [slot[0] + 0.03, slot[1], 0.0])
    assert env.contact_facts()["pin_overlap"] and env.compute_stage() == 4
    # 2 cm above the channel floor: not yet
    _set_free(env, "stick_joint", [slot[0], slot[1], 0.02])
    assert not env.contact_facts()["pin_overlap"]
    env.close()


def test_hook_stage_constructed_states():
    env = HookPackageEnv(render_pixels=False)
    env.reset(seed=0)
    _park_arm(env, "left")
    _park_arm(env, "right")
    hook = env.data.geom("hook").xpos.copy()
    axis = env.data.geom("hook").xmat.reshape(3, 3)[:, 2]
    axis = axis if axis[1] < 0 else -axis
    for out, hooked in ((0.05, True), (0.02, True), (0.11, False)):
        hole = hook + out * axis  # the handle hole 'out' metres along the hook from the wall face
        _set_free(env, "package_joint", hole - [0, 0, 0.11])
        f = env.contact_facts()
        assert f["pin_overlap"] == hooked, out
        assert (env.compute_stage() == 4) == hooked
    env.close()


def test_pour_stage_constructed_states():
    env = PourTestTubeEnv(render_pixels=False)
    env.reset(seed=0)
    t1, t2 = np.array([0.08, 0.0, 0.10]), np.array([-0.08, 0.0, 0.10])  # lifted tube bottoms
    _set_free(env, "tube1_joint", t1)
    _set_free(env, "tube2_joint", t2)
    _set_free(env, "ball_joint", t1 + [0, 0, -0.04 + 0.015])
    _place_arm(env, "right", t1 + [0.003, 0, 0.055], HORIZONTAL_RIGHT, SQUEEZE(0.0185))
    _place_arm(env, "left", t2 + [-0.003, 0, 0.055], HORIZONTAL_LEFT, SQUEEZE(0.0185))
    f = env.contact_facts()
    assert f["right_tube1"] and f["left_tube2"] and not f["tube1_on_table"] and not f["tube2_on_table"]
    assert not f["ball_in_tube2"] and env.compute_stage() == 2
    # the ball inside tube 2: poured
    _set_free(env, "ball_joint", t2 + [0, 0, -0.04 + 0.03])
    assert env.contact_facts()["ball_in_tube2"] and env.compute_stage() == 3
    env.close()


# -- experts -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name,seed", [(t, 0) for t in TASKS])
def test_expert_solves_fixed_seed(name, seed):
    env = gym.make(get_task(name).gym_id, render_pixels=False)
    expert = make_expert(name, env, seed=seed)
    obs, info = env.reset(seed=seed)
    expert.reset(obs, info)
    cam0 = obs["agent_pos"][CAMERA].copy()
    success, stages, cam_moved = False, [], 0.0
    for _ in range(get_task(name).max_episode_steps):
        action = expert.act(obs, info)
        assert env.action_space.contains(action)
        obs, _, terminated, truncated, info = env.step(action)
        stages.append(info["stage"])
        cam_moved = max(cam_moved, float(np.abs(obs["agent_pos"][CAMERA] - cam0).max()))
        if info["is_success"]:
            success = True
        if terminated or truncated:
            break
    env.close()
    assert success, f"stages {stages}"
    assert max(stages) == info["max_reward"]
    assert cam_moved > 0.05  # the camera arm takes part


def test_no_gl_traceback_at_exit_without_close():
    import subprocess
    import sys

    code = (
        "import gymnasium as gym, vita_bench\n"
        "env = gym.make('vita_bench/CubeTransfer-v0', image_size=(24, 32))\n"
        "env.reset(seed=0)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "MUJOCO_GL": "egl"})
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "EGLError" not in r.stderr, r.stderr
