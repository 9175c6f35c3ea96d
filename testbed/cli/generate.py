"""``testbed generate SEED``: random missions from a seeded grammar, inside an airframe's
envelope (:mod:`testbed.flight.generator`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from testbed.cli.base import EXIT_OK
from testbed.errors import InputError


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed generate`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("generate", help="write random missions (testbed.flight.generator): "
                                         "seeded, inside an airframe's envelope")
    sp.add_argument("seed", metavar="SEED", type=int, help="first mission seed")
    sp.add_argument("--aircraft", metavar="A", default="c172x", help="airframe (default c172x)")
    sp.add_argument("--count", metavar="N", type=int, default=1, help="missions SEED .. SEED+N-1 (default 1)")
    sp.add_argument("--minutes", metavar="LO-HI", default="8-30",
                    help="planned duration range, minutes (default 8-30)")
    sp.add_argument("--out", metavar="DIR", help="write DIR/random-<seed>.toml (default: print the TOML)")
    return sp


def cmd_generate(a) -> int:
    from testbed.flight.airframes import load_airframe
    from testbed.flight.generator import check_duration_range, generate_mission, generated_name
    from testbed.flight.missions import mission_from_text

    if not 1 <= a.count <= 10000:
        raise InputError(f"--count: {a.count} is out of range (allowed: 1 <= N <= 10000)")
    if a.seed < 0:
        raise InputError(f"SEED: {a.seed} is out of range (allowed: SEED >= 0)")
    try:
        lo, hi = (float(x) * 60.0 for x in a.minutes.split("-"))
        check_duration_range(lo, hi)
    except ValueError:
        raise InputError(f"--minutes: {a.minutes!r} is not a range (allowed: LO-HI minutes, "
                         f"1 <= LO <= HI <= 360)") from None
    af = load_airframe(a.aircraft)
    out = Path(a.out) if a.out else None
    for seed in range(a.seed, a.seed + a.count):
        name = generated_name(seed, lo, hi)
        text = generate_mission(seed, af, min_s=lo, max_s=hi)
        mission_from_text(text, name)          # the check every generated mission passes
        if out is None:
            print(text, end="\n" if a.count > 1 else "")
            continue
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{name}.toml"
        path.write_text(text)
        print(path)
    return EXIT_OK
