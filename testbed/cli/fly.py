"""``testbed fly MISSION``: fly a mission (or read its truth from the cache), write the run
directory's truth and flight figure, print the flight summary."""

from __future__ import annotations

import argparse

from testbed.cli.base import EXIT_OK, json_text, load_truth, mission_args, plot_format_arg


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed fly`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("fly", help="fly a mission (or reuse the truth cache), write truth.parquet and flight.png")
    mission_args(sp)
    sp.add_argument("--out", metavar="DIR", default="runs/latest", help="run directory (default runs/latest)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.add_argument("--no-plots", "--no-plot", dest="no_plot", action="store_true",
                    help="skip flight.png (--no-plot: the older spelling)")
    sp.add_argument("--no-cache", action="store_true", help="fly even if the truth is cached")
    plot_format_arg(sp)
    return sp


def cmd_fly(a) -> int:
    from testbed.flight.summary import flight_summary, format_summary
    from testbed.io.rundir import write_truth
    from testbed.plots import plot_flight

    _, truth, meta, cached, out = load_truth(a.mission, a.aircraft, a.imu_rate, a.seed,
                                              show_progress=True,
                                              use_cache=not a.no_cache, out=a.out)
    write_truth(out, truth, meta)
    files = [str(out / "truth.parquet"), str(out / "run.json")]
    if not a.no_plot:
        files.append(str(plot_flight(truth, meta, out / f"flight.{a.plot_format}")))
    s = flight_summary(truth, meta)
    s.update(from_cache=cached, out_dir=str(out), files=files)
    if not cached:
        s["wall_s"] = meta.get("wall_s")
    if a.json:
        print(json_text(s, indent=2))
    else:
        how = "from the truth cache" if cached else (
            f"flown in {meta['wall_s']:.1f} s ({s['duration_s'] / meta['wall_s']:.0f}x real time)")
        print(format_summary(s, ["", f"truth {how}; wrote " + ", ".join(files)]))
    return EXIT_OK
