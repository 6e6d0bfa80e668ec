"""The online ``Identifier`` in 3-D (issue #23 item 7): (3,) positions, the box, the 3-D
action sets, orientations carried, save/load bit-identical; and docs/ros2.md's
``PoseStamped`` node run with stand-in ROS modules. One small bank (fixed-3d and
prismatic-3d, 64 particles per type), compiled once for the module."""

import re
import sys
import types
import zipfile
from pathlib import Path

import jax
import numpy as np
import pytest

import mechppl
from mechppl.actions import ActionSet, get_action_set
from mechppl.app.identifier_config import _action_set_config, _action_set_from
from mechppl.models.instances_3d import get_spatial_instance

ROOT = Path(__file__).resolve().parents[1]
TYPES = ("fixed-3d", "prismatic-3d")
OPTIONS = dict(types=TYPES, n_particles=64, noise=(0.02, 0.01), cache=False)
DRAWER = get_spatial_instance("3d/drawer")


def _turn_z(deg: float) -> np.ndarray:
    """(w, x, y, z) of a turn by ``deg`` about z."""
    h = np.radians(deg) / 2
    return np.array([np.cos(h), 0.0, 0.0, np.sin(h)])


class _Drawer:
    """The 3-D drawer answering pushes: noise-free step, N(0, 1 cm²) observation (seeded)."""

    def __init__(self, seed=0):
        self.x, self.rng = DRAWER.start(), np.random.default_rng(seed)

    def push(self, target):
        self.x = DRAWER.step(self.x, jax.numpy.asarray(target, jax.numpy.float32))
        return np.asarray(DRAWER.handle(self.x), float) + self.rng.normal(0, 0.01, 3)


@pytest.fixture(scope="module")
def pushed():
    """An identifier after 4 pushes on the drawer, each with an orientation."""
    ident = mechppl.Identifier("particle", "racing", seed=3, **OPTIONS)
    world = _Drawer()
    for i in range(4):
        tg = ident.propose_action()
        ident.update(tg, world.push(tg), orientation=_turn_z(5.0 * i))
    return ident


def test_a_3d_identifier_takes_3d_pushes_and_carries_orientations(pushed):
    assert pushed.dim == 3 and pushed.action_set == get_action_set("relative-3d")
    assert pushed.n_steps == 4 and pushed.position.shape == (3,)
    np.testing.assert_array_equal(pushed.orientations, [_turn_z(5.0 * i) for i in range(4)])
    log = pushed.log()
    assert log.dim == 3 and log.orientations.shape == (4, 4)
    # a relative-3d target is the last observation (clipped to the box) + 0.12 m
    tg = pushed.propose_action()
    step = tg - np.clip(pushed.position, -0.15, 0.15)
    assert abs(np.linalg.norm(step) - 0.12) < 1e-6 and np.all(np.abs(tg) <= 0.15 + 1e-9)
    assert abs(sum(pushed.posterior().values()) - 1) < 1e-6
    pred = pushed.predict(np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.1]]), num_samples=64)
    assert pred.mean.shape == (2, 3) and pred.cov.shape == (2, 3, 3)
    # the nominal prediction of fixed-3d is the origin, wherever the push goes
    np.testing.assert_allclose(pred.nominal[:, pred.hypotheses.index("fixed-3d")], 0, atol=1e-7)
    with pytest.raises(ValueError, match=r"targets must have shape \(N, 3\)"):
        pushed.predict([0.1, 0.0])


def test_save_and_load_continue_bit_identically_in_3d(pushed, tmp_path):
    path = pushed.save(tmp_path / "i.npz")
    with zipfile.ZipFile(path) as z:
        assert "orientations.npy" in z.namelist()
    back = mechppl.Identifier.load(path, cache=False)
    assert back.dim == 3 and back.action_set == pushed.action_set
    np.testing.assert_array_equal(back.orientations, pushed.orientations)
    np.testing.assert_array_equal(back.position, pushed.position)
    np.testing.assert_array_equal(back.key, pushed.key)
    a = mechppl.Identifier.load(path, cache=False)  # two copies continue the same way
    for ident in (a, back):
        tg = ident.propose_action()
        ident.update(tg, np.zeros(3), orientation=_turn_z(30.0))
    np.testing.assert_array_equal(a.log().targets, back.log().targets)
    leaves = (jax.tree_util.tree_leaves(a.state), jax.tree_util.tree_leaves(back.state))
    for u, v in zip(*leaves, strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))
    # a saved file whose orientation is not a unit quaternion is refused on load
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    bad = tmp_path / "bad.npz"
    with zipfile.ZipFile(bad, "w") as z:
        for n, data in members.items():
            if n == "orientations.npy":
                import io

                buf = io.BytesIO()
                np.save(buf, np.full((4, 4), 0.9))
                data = buf.getvalue()
            z.writestr(n, data)
    with pytest.raises(ValueError, match="unit quaternions"):
        mechppl.Identifier.load(bad, cache=False)


def test_3d_inputs_are_checked(pushed):
    ident = mechppl.Identifier("particle", "racing", seed=0, **OPTIONS)
    for args, kw, needle in [
        (((0.1, 0.0), (0.0, 0.0, 0.0)), {}, r"target must have shape \(3,\) \(x, y, z\)"),
        (((0.1, 0.0, 0.2), (0.0, 0.0, 0.0)), {}, r"outside the workspace box"),
        (((0.1, 0.0, 0.0), (0.0, 0.0, 0.0)), {"orientation": (1, 0, 0)}, r"shape \(4,\)"),
        (((0.1, 0.0, 0.0), (0.0, 0.0, 0.0)), {"orientation": (0.5, 0, 0, 0)}, "length 0.5"),
    ]:
        with pytest.raises(ValueError, match=needle):
            ident.update(*args, **kw)
    assert ident.n_steps == 0  # nothing was taken in
    with pytest.raises(ValueError, match="every push or with none"):
        pushed.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # it came with orientations
    with pytest.raises(ValueError, match=r"position must have shape \(3,\)"):
        ident.propose_action((0.0, 0.0))
    with pytest.raises(ValueError, match="use the action set 'relative-3d'"):
        mechppl.Identifier("particle", action_set=get_action_set("relative"), **OPTIONS)


def test_the_action_set_config_reads_the_3d_sets():
    for name in ("absolute-3d", "relative-3d"):
        assert _action_set_config(get_action_set(name)) == name
        assert _action_set_from(name) == get_action_set(name)
    own = ActionSet("relative", np.array([[0.1, 0.0, 0.0], [0.0, 0.0, -0.1]]))
    cfg = _action_set_config(own)
    assert cfg == {"mode": "relative", "vectors": [[0.1, 0.0, 0.0], [0.0, 0.0, -0.1]]}
    back = _action_set_from(cfg)
    assert back.dim == 3 and np.array_equal(back.vectors, own.vectors)
    with pytest.raises(ValueError, match=r"\[x, y, z\] triples"):
        _action_set_from({"mode": "relative", "vectors": [[0.1, 0.0, 0.0], [0.1, 0.0]]})


# --- docs/ros2.md's PoseStamped node -------------------------------------------------------


class _Msg:
    def __init__(self, **kw):
        self.__dict__.update(kw)


def _fake_ros(monkeypatch):
    """``rclpy``, ``rclpy.node`` and ``geometry_msgs.msg`` stand-ins: a Node that records
    what it publishes and which callback it subscribed."""

    class Node:
        def __init__(self, name):
            self.name, self.published, self.callbacks, self.logged = name, [], {}, []

        def create_publisher(self, msg_type, topic, depth):
            return _Msg(publish=self.published.append)

        def create_subscription(self, msg_type, topic, callback, depth):
            self.callbacks[topic] = callback

        def get_logger(self):
            return _Msg(info=self.logged.append)

    mods = {
        "rclpy": types.ModuleType("rclpy"),
        "rclpy.node": types.ModuleType("rclpy.node"),
        "geometry_msgs": types.ModuleType("geometry_msgs"),
        "geometry_msgs.msg": types.ModuleType("geometry_msgs.msg"),
    }
    mods["rclpy"].init = mods["rclpy"].spin = lambda *a: None
    mods["rclpy.node"].Node = Node
    mods["geometry_msgs.msg"].Point = _Msg
    mods["geometry_msgs.msg"].PoseStamped = _Msg
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)


def _pose_stamped(frame, position, quat_wxyz):
    w, x, y, z = quat_wxyz
    return _Msg(
        header=_Msg(frame_id=frame),
        pose=_Msg(
            position=_Msg(x=position[0], y=position[1], z=position[2]),
            orientation=_Msg(x=x, y=y, z=z, w=w),  # ROS's order
        ),
    )


def test_the_ros2_pose_stamped_node_runs_with_fake_messages(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # the node saves identifier.npz here
    text = (ROOT / "docs" / "ros2.md").read_text()
    block = re.findall(r"```python\n(.*?)```", text, re.S)[-1]
    assert "PoseStamped" in block and "orientation=orientation" in block
    _fake_ros(monkeypatch)
    ns = {"__name__": "ros2_doc"}
    exec(compile(block, "docs/ros2.md", "exec"), ns)
    ns["TYPES"] = TYPES  # the small bank of this module (the docs' six types compile long)
    opts = {k: v for k, v in OPTIONS.items() if k != "types"}
    node = ns["Identify3D"](**opts)
    assert node.ident.dim == 3 and len(node.published) == 1
    world = _Drawer(seed=1)
    for i in range(6):  # until it is sure (P > 0.99) and stops pushing
        target = np.array([node.published[-1].x, node.published[-1].y, node.published[-1].z])
        np.testing.assert_array_equal(target, node.target)
        pose = _pose_stamped("grasp", world.push(target), _turn_z(10 * i))
        node.callbacks["gripper/pose"](pose)
        if len(node.published) == i + 1:
            break
    n = node.ident.n_steps
    assert n == i + 1 < 6 and len(node.published) == n
    assert node.logged[-2] == "most probable: prismatic-3d (1.000)", node.logged
    assert "prismatic-3d" in node.logged[-1] and (tmp_path / "identifier.npz").is_file()
    # (x, y, z, w) in the message became (w, x, y, z): the turns about z, in order
    np.testing.assert_allclose(node.ident.orientations, [_turn_z(10 * i) for i in range(n)])
    back = mechppl.Identifier.load("identifier.npz", cache=False)
    np.testing.assert_array_equal(back.orientations, node.ident.orientations)
    with pytest.raises(ValueError, match="transform it into 'grasp'"):
        node.callbacks["gripper/pose"](_pose_stamped("base_link", (0, 0, 0), _turn_z(0)))
