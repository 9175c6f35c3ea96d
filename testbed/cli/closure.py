"""``testbed closure MISSION``: integrate the perfect IMU with the strapdown from the truth's
initial state and print the truth-closure errors."""

from __future__ import annotations

import argparse

from testbed.cli.base import EXIT_OK, json_text, load_truth, mission_args


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed closure`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("closure", help="integrate the perfect IMU with the strapdown and print the truth-closure errors")
    mission_args(sp)
    sp.add_argument("--gravity", choices=("j2", "normal"), default="j2",
                    help="INS gravity model: j2 (JSBSim's, default) or normal (Somigliana: shows the mismatch)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    return sp


def cmd_closure(a) -> int:
    from testbed.closure import closure_summary

    _, truth, meta, _, _ = load_truth(a.mission, a.aircraft, a.imu_rate, a.seed,
                                       show_progress=True)
    r = closure_summary(truth, meta, gravity=a.gravity)
    if a.json:
        print(json_text(r, indent=2))
    else:
        print(_format_closure(r))
    return EXIT_OK


def _format_closure(r: dict) -> str:
    return (f"closure of {r['mission']} on {r['aircraft']} ({r['duration_s']:.0f} s at "
            f"{r['imu_rate_hz']:.0f} Hz, perfect IMU, {r['gravity']} gravity, vertical channel open):\n"
            f"  max horizontal position error {r['pos_err_h_m']:.3e} m\n"
            f"  max vertical position error   {r['pos_err_v_m']:.3e} m\n"
            f"  max velocity error            {r['vel_err_mps']:.3e} m/s\n"
            f"  max attitude error            {r['att_err_deg']:.3e} deg")
