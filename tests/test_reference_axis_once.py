"""The azimuth's reference axis, when none is named, is chosen once: by the settle, on its still
window, and passed on to the estimator's alignment, which takes it and chooses none of its own. At
the rule's 1° tie two windows of the same still block can fall on either side of the margin; the
alignment still refers its azimuth to the settle's axis."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sinsbench.core.attitude import tangent_from_up_and_reference
from sinsbench.core.coefficients import CoefficientSet
from sinsbench.core.countdown import Countdown
from sinsbench.core.plan import builtin_plan
from sinsbench.core.pose_check import AXIS_TIE_RAD, check_still_pose, most_horizontal_axis
from sinsbench.core.site import Site
from sinsbench.core.units import DEG, MG
from sinsbench.estimators import ESTIMATORS, make_estimator
from sinsbench.estimators.base import Estimator
from sinsbench.session.replay import replay
from sinsbench.sim.scenarios import load_scenario

from .test_session import SHORT, run

X, Y, Z = np.eye(3)
DT = 0.01


def _up(elevation_deg: tuple[float, float]) -> np.ndarray:
    """Up in body axes with body X and Y at these angles above the horizontal (Z near up)."""
    x, y = (math.sin(e * DEG) for e in elevation_deg)
    return np.array([x, y, math.sqrt(1.0 - x * x - y * y)])


def _still(site: Site, up_b: np.ndarray, n: int = 500) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free raw increments (m/s, rad) of an ideal block still in pose ``up_b``, +X at the site's
    azimuth."""
    C_bt = tangent_from_up_and_reference(up_b, X)
    f_b = site.g * up_b
    w_b = C_bt.T @ site.w_ie_t(site.azimuth_rad)
    return np.tile(f_b * DT, (n, 1)), np.tile(w_b * DT, (n, 1))


def _refers_to(C_bt: np.ndarray, axis_b: np.ndarray, up_b: np.ndarray) -> bool:
    """Whether tangent axis 1 of ``C_bt`` is the horizontal projection of ``axis_b``."""
    h = axis_b - np.dot(axis_b, up_b) * up_b
    return bool(np.allclose(C_bt[0], h / np.linalg.norm(h), atol=1e-9))


@pytest.mark.parametrize("name", [*ESTIMATORS, "plan"])
def test_the_alignment_takes_the_settles_axis_at_the_tie(name: str) -> None:
    site = Site(35.69 * DEG, 1190.0, 30.0 * DEG, X, reference_axis_given=False)
    settle_up, align_up = _up((2.99, 2.0)), _up((3.01, 2.0))  # X within the 1° margin of Y, then just past it
    pose = check_still_pose(site, site.g * settle_up, 1.0 * MG)
    assert pose.error is None and pose.reference_axis_chosen
    assert pose.site.reference_axis_b.tolist() == X.tolist()  # the settle's window: X (first of the tie)
    assert most_horizontal_axis(align_up).tolist() == Y.tolist()  # the rule on the next window alone: Y
    assert math.degrees(AXIS_TIE_RAD) == pytest.approx(1.0)
    lab = CoefficientSet()

    def new() -> Estimator:
        if name == "plan":
            return make_estimator("batch", lab, site, DT, Countdown(stages=4), plan=builtin_plan("flip", np.eye(3)))
        return make_estimator(name, lab, site, DT, Countdown())

    dv, dth = _still(site, align_up)
    passed = new()
    al = passed.align(dv, dth, None, pose.site.reference_axis_b)
    up_b = al.specific_force_b / np.linalg.norm(al.specific_force_b)
    assert _refers_to(al.C_bt, X, up_b) and not _refers_to(al.C_bt, Y, up_b)
    assert al.azimuth_rad == pytest.approx(30.0 * DEG)  # the surveyed azimuth, of the settle's axis
    # without the settle's axis the alignment would have chosen again, on its own window: Y
    alone = new().align(dv, dth)
    assert _refers_to(alone.C_bt, Y, up_b)


@pytest.mark.slow
def test_a_session_at_the_tie_aligns_on_the_axis_its_settle_chose(tmp_path: Path) -> None:
    """A block whose Y and Z axes stand the rule's margin apart in how horizontal they are (X near
    up): the settle window and the alignment window may fall on either side of it; whichever axis
    the settle named, the alignment refers its azimuth to it, and the replay, which reads the axis
    from the record, reproduces the session."""
    sc = load_scenario("quiet").spec  # X up
    # Y above Z by the margin less 0.0035°: this block's settle window then sees Y just past it
    # (+0.0016°, Z alone is chosen) and its alignment window just within (−0.0017°, the rule there
    # alone would name Y): an alignment that chose again disagreed with the settle and its replay
    e_y, e_z = 1.5 * DEG, 1.5 * DEG - AXIS_TIE_RAD + 0.0035 * DEG
    up = np.array([0.0, math.sin(e_y), math.sin(e_z)])
    up[0] = math.sqrt(1.0 - up[1] ** 2 - up[2] ** 2)
    spec = replace(sc, up_b=up)
    site = replace(sc.site, azimuth_rad=None, reference_axis_b=X, reference_axis_given=False)  # gyrocompassing
    events: list = []
    result, _block, folder, _held = run(  # a CAN block streams from the session's start: the same samples each run
        "can-virtual", tmp_path, config=replace(SHORT, stages=1), spec=spec, site=site,
        on_event=events.append, short_settle=True,
    )  # fmt: skip
    assert result["status"] in ("written", "no-go"), result["message"]
    pose = next(e for e in events if e["event"] == "pose")
    axis = np.asarray(pose["reference_axis_b"], dtype=float)
    assert pose["reference_axis_chosen"] and axis.tolist() in (Y.tolist(), Z.tolist())
    settle_up = np.asarray(pose["up_b"], dtype=float)
    al = result["alignment"]
    C_bt = np.asarray(al["C_bt"], dtype=float)
    align_up = C_bt[2]  # tangent axis 3 is up
    for u in (settle_up, align_up):  # both windows stand at the tie: within 0.05° of the margin
        e = np.arcsin(np.abs(u))
        assert abs(e[1] - e[2] - AXIS_TIE_RAD) < 0.05 * DEG
    assert _refers_to(C_bt, axis, align_up)
    assert replay(folder).identical
