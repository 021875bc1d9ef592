"""``accept`` reproducible per seed with its plots linked (or said to be skipped), and ``offline``
saying when the corrections made navigation worse and why."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

from sinsbench.cli import main
from sinsbench.commands.offline import worse_reasons
from sinsbench.core.units import DEG_PER_H

NUMBERS = ("corrections", "stages", "alignment", "windows", "acceptance_z")


def _have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.slow
def test_accept_gives_the_same_numbers_for_the_same_seed_and_links_its_plots(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # run 1 without matplotlib (an import of it fails, as on a machine without it), two scenarios
    # (what test_session's test_accept_runs_scenarios_and_reports ran: its quiet session was this one)
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "matplotlib", None)
        assert main(["accept", "quiet", "paper-test-3", "--report", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "plots skipped" in out and "pip install 'sinsbench[plots]'" in out
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert [s["pass"] for s in summary] == [True, True]
    v = json.loads((tmp_path / "a" / "paper-test-3" / "verdict.json").read_text())
    nav = v["navigation_60s"]
    assert nav["with what the block holds"] < nav["lab set only"]
    # the test-3 block's stored Y gyro bias was raised by 70 %: the truth carries it and the session found it
    assert v["truth"]["g_b_rad_s"][1] == pytest.approx(0.7 * 2.77 * DEG_PER_H, rel=0.1)
    assert (tmp_path / "a" / "summary.md").read_text().count("PASS") == 2
    assert (tmp_path / "a" / "quiet" / "record" / "result.json").exists()
    summary_a = (tmp_path / "a" / "summary.md").read_text()
    assert "pip install 'sinsbench[plots]'" in summary_a and not (tmp_path / "a" / "quiet" / "navigation.png").exists()
    # run 2, the same scenario and seed, with matplotlib where it is installed
    assert main(["accept", "quiet", "--report", str(tmp_path / "b"), "--seed", "1"]) == 0  # quiet's own seed
    va, vb = (json.loads((tmp_path / r / "quiet" / "verdict.json").read_text()) for r in "ab")
    sa, sb = (json.loads((tmp_path / r / "quiet" / "session.json").read_text()) for r in "ab")
    va.pop("plot"), vb.pop("plot")
    assert va == vb and va["seed"] == 1  # truth, 60 s radial errors, verdict: identical
    assert {k: sa[k] for k in NUMBERS} == {k: sb[k] for k in NUMBERS}
    summary_b = (tmp_path / "b" / "summary.md").read_text()
    links = re.findall(r"\]\(([^)]+\.png)\)", summary_b)
    if _have_matplotlib():
        assert links and all((tmp_path / "b" / link).is_file() for link in links)
        assert "quiet/navigation.png" in links
    else:
        assert "pip install 'sinsbench[plots]'" in summary_b


@pytest.mark.slow
def test_offline_says_when_the_corrections_made_navigation_worse_and_why(capsys: pytest.CaptureFixture[str]) -> None:
    """paper-test-2 (vibration along X all through the countdown and the navigation) with the
    paper's estimator: its corrections navigate worse than the lab set alone (24.8 m against
    11.5 m), and the output says so, with why. (The batch estimator's corrections navigate this
    record better than the lab set since it carries the motion, 6.6 m: no longer the case.)"""
    assert main(["offline", "paper-test-2", "--estimator", "paper"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    lab = float(re.search(r"lab set only: ([\d.]+) m", out).group(1))
    corr = float(re.search(r"with corrections: ([\d.]+) m", out).group(1))
    assert corr > lab
    assert f"made this navigation worse by {corr - lab:.2f} m" in out
    assert "within the noise of one run" in out and "with the injected truth it would be" in out
    assert "vibrates during the navigation" in out
    assert "f_b X, f_b Y cannot be observed" in out


def test_the_reasons_follow_the_numbers() -> None:
    # an estimate far off the truth, a lab-only error mostly removed by the truth, no vibration
    why = worse_reasons(10.0, 12.0, 2.0, 1.0, False, [], ["f_b Z -4.0σ"])
    assert len(why) == 1 and "the estimate itself is off" in why[0] and "f_b Z -4.0σ" in why[0]
    # within the noise; the truth leaves most of the error; vibration; unobservable terms
    why = worse_reasons(10.0, 11.0, 9.5, 1.0, True, ["f_b X"], [])
    assert "within the noise" in why[0] and "±1.00 m" in why[0]
    assert any("95% of the lab-only error" in w for w in why)
    assert any("vibrates" in w for w in why) and any("f_b X cannot be observed" in w for w in why)


@pytest.mark.slow
def test_offline_says_nothing_of_the_kind_when_the_corrections_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["offline", "quiet", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    nav = doc["navigation_radial_error_m"]
    assert nav["with corrections"] < nav["lab set only"]
    assert doc["navigation_worse_with_corrections"] is False and doc["navigation_why_worse"] == []
