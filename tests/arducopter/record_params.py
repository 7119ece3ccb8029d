"""Record an ArduCopter SITL binary's full parameter list into tests/data/, the list the unit tests
check every parameter name against without a binary (tests/unit/test_param_names_on_firmware.py).

    python tests/arducopter/record_params.py /path/to/arducopter [--out FILE]

Starts the binary as test_parameters.py does (ArduPilot's own physics, wiped, --model x; ArduPilot's
copter.parm and copter-X.parm, our parameter file for its naming, sitl-quad.parm), reads every
parameter with PARAM_REQUEST_LIST and writes {"source": ..., "types": {NAME: MAV_PARAM_TYPE}}.
The default FILE is the one the tests look for, from the firmware version in the binary.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from acsitl import firmware_version, is_legacy, params_snapshot, plain_sitl, read_all_params  # noqa: E402


def record(binary: Path, out: Path, source: str) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        with plain_sitl(binary, Path(tmp) / "sitl.log", instance=6) as port:
            params = read_all_params(port)
    if len(params) < 500:
        print(f"record_params.py: only {len(params)} parameters read from {binary}", file=sys.stderr)
        return 1
    lines = ["{", f'"source": {json.dumps(source)},', '"types": {']
    names = sorted(params)
    lines += [f'"{n}": {int(params[n][1])}' + ("," if i < len(names) - 1 else "") for i, n in enumerate(names)]
    lines += ["}", "}"]
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"{out}: {len(names)} parameters")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("binary", type=Path)
    ap.add_argument("--out", type=Path, help="default: tests/data/arducopter-<version>-params.json")
    ap.add_argument("--what", default="", help="where the binary comes from, for the file's 'source'")
    args = ap.parse_args(argv)
    version = ".".join(map(str, firmware_version(args.binary)))
    parm = "sparo-arducopter-legacy.parm" if is_legacy(args.binary) else "sparo-arducopter.parm"
    source = (f"ArduCopter {version} SITL{f' ({args.what})' if args.what else ''}, --model x, wiped eeprom "
              f"+ copter.parm, copter-X.parm (or sitl-frame-x.parm), {parm}, sitl-quad.parm, sitl-rtk.parm; PARAM_REQUEST_LIST")
    return record(args.binary, args.out or params_snapshot(args.binary), source)


if __name__ == "__main__":
    raise SystemExit(main())
