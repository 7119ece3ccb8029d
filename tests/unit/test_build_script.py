"""sitl/build_arducopter_sitl.sh: the project's own ArduCopter SITL build, from ArduPilot on GitHub.
Not built here (network, 15 minutes of compiling): what it would run (`--print`), and that bad
arguments are one line and exit 2."""
from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "sitl" / "build_arducopter_sitl.sh"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=30)


def test_it_clones_ardupilot_from_github_and_builds_copter_outside_the_repository(tmp_path):
    ap = tmp_path / "ardupilot"
    r = run("--print", "--jobs", "3", str(ap))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == f"git clone --filter=blob:none --no-checkout https://github.com/ArduPilot/ardupilot.git {ap} "
    assert any("checkout -q --detach 64a9c7877bcfd358903a0dbbe6c67711fc0838e5" in x for x in lines)
    assert any("submodule update --init" in x and "modules/waf" in x and "modules/mavlink" in x for x in lines)
    assert any(x.endswith("./waf configure --board sitl --no-submodule-update --disable-tests ") for x in lines)
    assert any(x.endswith("./waf copter -j3 ") for x in lines)
    assert any(f"-o {tmp_path}/bind_loopback.so {ROOT}/sitl/bind_loopback.c" in x for x in lines)
    assert not ap.exists()                                  # --print runs nothing
    assert "../shared" not in SCRIPT.read_text()


def test_a_release_tag_and_another_repository(tmp_path):
    r = run("--print", "--ref", "Copter-4.6.2", "--repo", "/srv/mirrors/ardupilot", str(tmp_path / "ap"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0].startswith("git clone --no-checkout /srv/mirrors/ardupilot ")   # local: no filter
    assert "checkout -q --detach Copter-4.6.2" in r.stdout


def test_bad_arguments_are_one_line_and_exit_2(tmp_path):
    for args, words in [((), "AP_DIR"), (("--jobs", "0", str(tmp_path)), "--jobs"),
                        (("--frobnicate", str(tmp_path)), "unknown option"),
                        ((str(ROOT / "ardupilot"),), "inside this repository")]:
        r = run(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and words in r.stderr, (args, r.stderr)
