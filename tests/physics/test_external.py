"""Third-party object models (``mechppl.physics.external``; issue #23 item 6).

Skipped unless the optional extra's asset packages are installed (``pip install --no-deps
gymnasium-robotics metaworld``; the default suite passes without them). No JAX program is
compiled here; each scene is built once per module.

* The loader's ground truth for Franka Kitchen's microwave against numbers read
  independently from the XML text (ElementTree and NumPy, no MuJoCo): the hinge's axis,
  its anchor in the world, the handle's radius, range, damping and dry friction; the
  robot, its actuators and every other joint are gone and our gripper is the one mocap
  body, tendon and actuator.
* One short drive of the microwave's handle by the compliant gripper: along the whole
  trace (every sub-step) the handle stays on its circle — at the radius from the hinge
  axis and in the circle's plane — within 2 mm, and the door turns.
"""

from __future__ import annotations

import importlib.util
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
if importlib.util.find_spec("gymnasium_robotics") is None:  # not imported: only its files
    pytest.skip(
        "the 'objects' extra is not installed (pip install --no-deps gymnasium-robotics)",
        allow_module_level=True,
    )

from mechppl.physics.external import OBJECTS, ObjectScene, asset_path  # noqa: E402


@pytest.fixture(scope="module")
def microwave():
    return ObjectScene("kitchen-microwave")


def _vec(el, attr, default="0 0 0"):
    return np.array([float(v) for v in el.get(attr, default).split()])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _xml_truth():
    """The microwave's hinge from the XML text: desk ∘ microwave (euler about z) ∘
    microroot ∘ microdoorroot, the joint's axis and range, the handle site's position in
    the door's frame, and the class ``microwave``'s joint defaults."""
    path = asset_path(OBJECTS["kitchen-microwave"])
    root = ET.parse(path).getroot()
    assert root.find("compiler").get("angle") == "radian"
    desk = root.find(".//body[@name='desk']")
    mw = desk.find("body[@name='microwave']")
    eul = _vec(mw, "euler")
    assert eul[0] == eul[1] == 0.0
    chain = ET.parse(Path(path).parent / "item_assets" / "microwave_chain.xml").getroot()
    microroot = chain.find("body[@name='microroot']")
    door = microroot.find("body[@name='microdoorroot']")
    joint = door.find("joint")
    site = door.find("site[@name='microhandle_site']")
    asset = ET.parse(Path(path).parent / "item_assets" / "microwave_asset.xml").getroot()
    defaults = asset.find(".//default[@class='microwave']/joint")
    R = _rz(eul[2])
    anchor = _vec(desk, "pos") + _vec(mw, "pos") + R @ (_vec(microroot, "pos") + _vec(door, "pos"))
    return {
        "axis": R @ _vec(joint, "axis"),
        "anchor": anchor,
        "yaw": eul[2],
        "site": _vec(site, "pos"),
        "range": tuple(float(v) for v in joint.get("range").split()),
        "damping": float(defaults.get("damping")),
        "frictionloss": float(defaults.get("frictionloss")),
    }


def test_microwave_ground_truth_matches_the_xml_text(microwave):
    ref = _xml_truth()
    t = microwave.truth
    assert t.kind == "hinge"
    np.testing.assert_allclose(t.axis, ref["axis"] / np.linalg.norm(ref["axis"]), atol=1e-9)
    assert t.range == pytest.approx(ref["range"], abs=1e-9)
    assert t.q0 == pytest.approx(0.5 * sum(ref["range"]), abs=1e-12)  # start="mid"
    # the handle at the start: the site turned by the yaw and the start angle about z
    handle = ref["anchor"] + _rz(ref["yaw"] + t.q0) @ ref["site"]
    np.testing.assert_allclose(t.handle, handle, atol=1e-9)
    radius = math.hypot(ref["site"][0], ref["site"][1])  # the axis is z: the site's (x, y)
    assert t.radius == pytest.approx(radius, abs=1e-9)  # 0.4871 m
    centre = np.array([ref["anchor"][0], ref["anchor"][1], handle[2]])
    np.testing.assert_allclose(t.pivot, centre - handle, atol=1e-9)
    half = 0.5 * (ref["range"][1] - ref["range"][0]) * radius
    assert t.to_stops == pytest.approx((-half, half), abs=1e-9)
    assert (t.damping, t.frictionloss, t.stiffness) == (ref["damping"], ref["frictionloss"], 0)


def test_robot_and_other_joints_removed_gripper_attached(microwave):
    m = microwave.model
    assert m.njnt == 1 and m.joint(0).name == "microwave"
    assert (m.nmocap, m.ntendon, m.nu, m.neq, m.nkey) == (1, 1, 1, 0, 0)
    names = {m.body(i).name for i in range(m.nbody)}
    assert not any(n.startswith("panda") for n in names)
    assert m.opt.gravity[2] == pytest.approx(-9.81)
    assert m.actuator_forcerange[0] == pytest.approx((-20.0, 0.0))


def test_drive_keeps_the_handle_on_the_hinge_circle(microwave):
    """Three pushes of 0.12 m (two opening the door, one back and up, off the circle's
    plane): every sub-step's handle within 2 mm of the radius and of the plane."""
    s, t = microwave, microwave.truth
    s.reset()
    tangent = np.cross(t.axis, -t.pivot) / t.radius
    far_r, far_z = 0.0, 0.0
    for target in (0.12 * tangent, 0.2 * tangent, 0.1 * tangent + [0, 0, 0.1]):
        _, tr = s.push(target, trace=True)
        rel = tr["handle"] - t.pivot
        along = rel @ t.axis
        radial = np.linalg.norm(rel - along[:, None] * t.axis, axis=1)
        far_r = max(far_r, float(np.max(np.abs(radial - t.radius))))
        far_z = max(far_z, float(np.max(np.abs(along))))
    assert far_r < 2e-3 and far_z < 2e-3, (far_r, far_z)
    turned = abs(s.joint_q() - t.q0)
    assert turned > 0.15, turned  # ≈ 0.1 m of arc at r = 0.487 m
    s.reset()
