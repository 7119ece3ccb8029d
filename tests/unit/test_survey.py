"""The survey's pure parts: the tip from the pose (p + R r_tip), the spread and the refusals with
real numbers, and the mission file written with only the surveyed anchor changed."""
from __future__ import annotations

import math
import random

import pytest

from sparo_mission.frames import quat_from_euler_zyx
from sparo_mission.mission import MissionError, load
from sparo_mission.survey import reading as rd
from sparo_mission.survey.command import SurveyOptions, options_problem
from sparo_mission.survey.mission_edit import with_anchor, write_anchor

TIP = (0.0, 0.0, 0.18)
LEVEL = (1.0, 0.0, 0.0, 0.0)


def _window(p, q=LEVEL, n=150, rate_hz=50.0, jitter_m=0.0, v=(0.0, 0.0, 0.0), seed=1):
    rng = random.Random(seed)
    return [rd.Sample(t_s=i / rate_hz, p_m=tuple(c + rng.gauss(0.0, jitter_m) for c in p), q=q, v_m_s=v)
            for i in range(n)]


def test_the_tip_of_a_rolled_vehicle_is_beside_it_not_above_it():
    # rolled 10 deg right (FLU roll about +x), nose east: the tip, 0.18 m up the body, leans south
    q = quat_from_euler_zyx(math.radians(10.0), 0.0, 0.0)
    r = rd.read(_window((1.0, 2.0, 1.5), q), TIP)
    assert r.tip_m == pytest.approx((1.0, 2.0 - 0.18 * math.sin(math.radians(10.0)),
                                     1.5 + 0.18 * math.cos(math.radians(10.0))), abs=1e-9)
    assert r.tip_m[1] == pytest.approx(1.96874, abs=1e-5)
    assert r.n == 150 and r.rate_hz == pytest.approx(50.0) and r.max_deviation_m == pytest.approx(0.0, abs=1e-12)
    # the axis of a 4 cm branch touched from below: 2 cm above the tip; hovering 0.5 m below: 0.52 m
    assert r.anchor_m(0.02)[2] == pytest.approx(r.tip_m[2] + 0.02)
    assert r.anchor_m(0.02, below_m=0.5)[2] == pytest.approx(r.tip_m[2] + 0.52)


def test_a_yawed_vehicle_with_an_offset_tip_turns_the_offset():
    # nose north (ENU yaw 90 deg), the tip 0.1 m forward: it is 0.1 m north of the vehicle
    r = rd.read(_window((0.0, 0.0, 1.0), quat_from_euler_zyx(0.0, 0.0, math.radians(90.0))), (0.1, 0.0, 0.18))
    assert r.tip_m == pytest.approx((0.0, 0.1, 1.18), abs=1e-9)


def test_spread_within_the_limit_is_accepted_beyond_it_refused_with_the_numbers():
    steady = rd.read(_window((1.0, 0.0, 2.0), jitter_m=0.002), TIP)
    assert steady.std_m == pytest.approx((0.002, 0.002, 0.002), rel=0.2)
    assert 0.004 < steady.max_deviation_m < 0.012
    assert rd.refusal(steady, max_spread_m=0.02) is None
    shaky = rd.read(_window((1.0, 0.0, 2.0), jitter_m=0.01), TIP)
    line = rd.refusal(shaky, max_spread_m=0.02)
    assert line is not None and f"the tip moved {shaky.max_deviation_m:.3f} m" in line and "0.020 m" in line
    assert "--max-spread" in line


def test_a_moving_vehicle_is_refused_even_when_its_window_is_tight():
    r = rd.read(_window((0.0, 0.0, 2.0), v=(0.15, 0.0, 0.0)), TIP)
    line = rd.refusal(r, max_spread_m=0.02)
    assert line is not None and "moving: 0.150 m/s" in line and "0.100 m/s" in line
    assert rd.refusal(r, max_spread_m=0.02, max_speed_m_s=0.2) is None


def test_too_few_samples_is_no_reading():
    with pytest.raises(ValueError, match="3 telemetry samples"):
        rd.read(_window((0.0, 0.0, 1.0), n=3), TIP)


def test_millimetres_and_no_negative_zero():
    assert rd.rounded_mm((1.23449, -0.0004, 2.0006)) == (1.234, 0.0, 2.001)
    assert math.copysign(1.0, rd.rounded_mm((-0.0004, 0.0, 0.0))[0]) == 1.0


@pytest.mark.parametrize("opts, words", [
    (SurveyOptions(window_s=0.1), "--window-s 0.1"),
    (SurveyOptions(window_s=math.nan), "--window-s nan"),
    (SurveyOptions(max_spread_m=0.0), "--max-spread 0"),
    (SurveyOptions(max_speed_m_s=-1.0), "--max-speed -1"),
    (SurveyOptions(below_m=-0.2), "--below -0.2"),
])
def test_bad_options_name_the_option(opts, words):
    assert options_problem(opts).startswith(words)
    assert options_problem(SurveyOptions()) is None


# -- the mission file -------------------------------------------------------------------------------
def _changed_lines(old: str, new: str) -> list[tuple[str, str]]:
    a, b = old.splitlines(), new.splitlines()
    assert len(a) == len(b)
    return [(x, y) for x, y in zip(a, b) if x != y]


@pytest.mark.parametrize("name", ["branch.yaml", "cable.yaml", "pole-obstacle.yaml", "two-branches.yaml"])
def test_only_the_anchor_line_changes_in_every_packaged_mission(missions_dir, name):
    text = (missions_dir / name).read_text()
    index = len(load(missions_dir / name).targets) - 1
    new, notes = with_anchor(text, index, (1.234, -0.5, 2.75))
    assert notes == []
    [(old_line, new_line)] = _changed_lines(text, new)
    assert "anchor_m:" in old_line and "anchor_m: [1.234, -0.5, 2.75]" in new_line
    # everything else on that line - the indentation, a trailing comment - is kept
    assert old_line.split("[")[0] == new_line.split("[")[0]
    assert old_line.split("]")[1].strip() == new_line.split("]")[1].strip()


def test_comments_other_targets_block_lists_and_another_indentation_are_kept():
    text = """\
# site: the oak by the barn, surveyed 2026-12-24
name: two
vehicle: {mass_kg: 2.3}
start_m: [0.0, 0.0, 1.5]
targets:
- name: near           # the low branch
  anchor_m: [2.0, 0.5, 2.5]   # typed in
  diameter_m: 0.04
- name: far
  anchor_m:
  - 4.0
  - 1.0
  - 3.0
  diameter_m: 0.03
"""
    new, notes = with_anchor(text, 1, (4.125, 0.875, 3.25))
    assert notes == []
    assert _changed_lines(text, new) == [("  - 4.0", "  - 4.125"), ("  - 1.0", "  - 0.875"), ("  - 3.0", "  - 3.25")]
    new, _ = with_anchor(text, 0, (2.25, 0.5, 2.5))
    # the comment stays in its column (the longer list takes one of its spaces)
    assert _changed_lines(text, new) == [("  anchor_m: [2.0, 0.5, 2.5]   # typed in",
                                          "  anchor_m: [2.25, 0.5, 2.5]  # typed in")]


def test_write_keeps_a_backup_and_refuses_an_anchor_that_makes_the_mission_invalid(tmp_path, missions_dir):
    path = tmp_path / "branch.yaml"
    original = (missions_dir / "branch.yaml").read_text()
    path.write_text(original)
    backup, _ = write_anchor(path, 0, (2.1, 0.4, 2.6))
    assert backup == tmp_path / "branch.yaml.bak" and backup.read_text() == original
    assert load(path).targets[0].anchor_m == (2.1, 0.4, 2.6)
    written = path.read_text()
    with pytest.raises(MissionError, match=r"targets\[0\]\.anchor_m: z = 0.2 m is too low"):
        write_anchor(path, 0, (0.0, 0.0, 0.2))      # the tip on the ground: under the minimum height
    assert path.read_text() == written and backup.read_text() == original
    assert not list(tmp_path.glob(".*survey-tmp"))


# -- the command's flow over a fake link (the edge): what is written, shown, refused and recorded ----
class _FakeLink:
    """What `survey` reads of the MAVSDK link: telemetry fields, the position verdict, the state.
    The vehicle sits at `p_m` with a seeded jitter (one new sample every 20 ms of loop time)."""

    def __init__(self, p_m, q=LEVEL, jitter_m=0.0, v=(0.0, 0.0, 0.0), verdict_ok=True, problem_after_s=None):
        import asyncio
        from types import SimpleNamespace

        from sparo_mission.vehicle.position_source import Verdict

        self._loop = asyncio.get_running_loop()
        self._t0 = self._loop.time()
        self._rng = random.Random(3)
        self._p, self._q, self._jitter, self._v = p_m, q, jitter_m, v
        self._problem_after_s = problem_after_s
        self.target_sysid = 1
        self.telemetry = SimpleNamespace(p_ned=(0.0, 0.0, 0.0), q_ned_frd=(1.0, 0.0, 0.0, 0.0), home_seen=True,
                                         home_ned=(0.0, 0.0, 0.0))
        line = "position source GPS (EK3_SRC1_POSXY 3): fix RTK fixed, h_acc 0.010 m, v_acc 0.015 m"
        self._verdict = Verdict(verdict_ok, "GPS (EK3_SRC1_POSXY 3)", 0.01 if verdict_ok else 1.5,
                                line if verdict_ok else line.replace("0.010", "1.500") + ": coarse")

    async def position_verdict(self):
        return self._verdict

    @property
    def state(self):
        from sparo_mission.types import VehicleState

        t = self._loop.time() - self._t0
        tick = int(t / 0.02)
        rng = random.Random(tick)
        p = tuple(c + rng.gauss(0.0, self._jitter) for c in self._p)
        problem = ("position source GPS: fix lost" if self._problem_after_s is not None
                   and t > self._problem_after_s else None)
        return VehicleState(stamp_s=tick * 0.02, p_m=p, v_m_s=self._v, q=self._q, link_ok=True, home_set=True,
                            position_problem=problem)


@pytest.fixture
def branch(tmp_path, missions_dir):
    path = tmp_path / "branch.yaml"
    path.write_text((missions_dir / "branch.yaml").read_text())
    return path


async def _survey(path, link_kwargs, **opts):
    from sparo_mission.survey.command import survey

    lines: list[str] = []
    code = await survey(load(path), 0, "udpin://fake", SurveyOptions(**opts), echo=lines.append,
                        port=_FakeLink(**link_kwargs))
    return code, lines


def _records(path):
    import json

    return [json.loads(x) for x in (path.parent / "branch.survey.jsonl").read_text().splitlines()]


async def test_a_still_tip_is_written_as_the_axis_point_and_recorded(branch):
    code, lines = await _survey(branch, {"p_m": (2.013, 0.488, 2.31), "jitter_m": 0.002})
    assert code == 0
    anchor = load(branch).targets[0].anchor_m
    # the tip 0.18 m above the vehicle, the axis of the 4 cm branch 0.02 m above the tip
    assert anchor == pytest.approx((2.013, 0.488, 2.51), abs=0.001)
    [record] = _records(branch)
    assert record["outcome"] == "written" and record["n"] >= 140 and record["anchor_m"] == list(anchor)
    assert record["previous_anchor_m"] == [2.0, 0.5, 2.5] and record["backup"].endswith("branch.yaml.bak")
    assert any(line.startswith("  written: targets[0].anchor_m") for line in lines)


async def test_dry_shows_without_writing_and_below_lifts_the_anchor(branch):
    before = branch.read_text()
    code, lines = await _survey(branch, {"p_m": (2.0, 0.5, 1.8)}, write=False, below_m=0.5)
    assert code == 0 and branch.read_text() == before and not (branch.parent / "branch.yaml.bak").exists()
    assert "  anchor  [2.000, 0.500, 2.500] m = tip + 0.520 m up (radius 0.020 m + below 0.500 m)" in lines
    assert _records(branch)[0]["outcome"] == "shown"


@pytest.mark.parametrize("link, words", [
    ({"p_m": (2.0, 0.5, 2.3), "jitter_m": 0.01}, "the tip moved 0.0"),
    ({"p_m": (2.0, 0.5, 2.3), "v": (0.0, 0.3, 0.0)}, "the vehicle is moving: 0.300 m/s"),
    ({"p_m": (2.0, 0.5, 2.3), "verdict_ok": False}, "survey refused: position source GPS (EK3_SRC1_POSXY 3): "
                                                    "fix RTK fixed, h_acc 1.500 m"),
    ({"p_m": (2.0, 0.5, 2.3), "problem_after_s": 1.0}, "during the window: position source GPS: fix lost"),
])
async def test_a_reading_that_cannot_be_an_anchor_is_refused_and_nothing_written(branch, link, words):
    from sparo_mission.survey.command import SurveyRefused

    before = branch.read_text()
    with pytest.raises(SurveyRefused) as refused:
        await _survey(branch, link)
    assert words in str(refused.value)
    assert branch.read_text() == before and not (branch.parent / "branch.yaml.bak").exists()
    [record] = _records(branch)
    assert record["outcome"] == "refused" and words.replace("survey refused: ", "") in record["reason"]


async def test_an_anchor_the_mission_rejects_is_invalid_input_and_not_written(branch):
    before = branch.read_text()
    with pytest.raises(MissionError, match=r"too low.*; the surveyed anchor was not written"):
        await _survey(branch, {"p_m": (0.0, 0.0, 0.0)})       # the vehicle on the ground at home
    assert branch.read_text() == before
    assert _records(branch)[0]["outcome"] == "not written"
