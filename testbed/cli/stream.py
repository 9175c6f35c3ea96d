"""``testbed stream SOURCE``: a run (or replay) directory, or a mission run first, as MAVLink 2
to ground stations in real time, and/or into a .tlog."""

from __future__ import annotations

import argparse
import sys

from testbed.cli.base import (EXIT_CHECK_FAILED, EXIT_INTERRUPTED, EXIT_OK, default_run_dir, json_text,
                              number_arg, out_dir, out_file, progress)
from testbed.errors import InputError
from testbed.resources import mission_file, mission_names


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed stream`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("stream", help="stream a run to ground stations as MAVLink 2 (master solution, truth, "
                                       "sensors; paced in real time) and/or write a .tlog")
    sp.add_argument("source", metavar="SOURCE",
                    help="run directory (from testbed run --out DIR; streamed as it is), replay directory "
                         "(from testbed replay LOG --out DIR: the log's reference as vehicle 2) or a mission "
                         "file or shipped mission's name (run first, into runs/<mission>-book-mems-s1)")
    sp.add_argument("--to", metavar="ADDRESS",
                    help="udpout:HOST:PORT (default udpout:127.0.0.1:14550, where QGroundControl and "
                         "Mission Planner listen), udpin:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT "
                         "(PX4 SITL connects to tcpin:127.0.0.1:4560); udpin/tcpin listen on HOST only "
                         "(127.0.0.1: this machine; 0.0.0.0: every interface, when you mean it) and "
                         "stream to the first ground station that comes")
    sp.add_argument("--bind", metavar="HOST[:PORT]",
                    help="local address of a udpout: (or tcp:) link, where the replies arrive (default: "
                         "127.0.0.1 for a loopback target, else the one address the route to the target "
                         "leaves from; never every interface unless you give 0.0.0.0)")
    sp.add_argument("--allow", metavar="HOST[:PORT]", action="append",
                    help="also hear (and answer) requests from this sender, any port without :PORT "
                         "(repeatable); by default only the peer is heard: udpout's target, the first "
                         "udpin sender or tcpin client; on udpin/tcpin only an allowed one can become the "
                         "peer. Packets from anyone else are dropped and counted (inbound_ignored)")
    sp.add_argument("--read-only", action="store_true",
                    help="answer nothing inbound: stream only (no parameters, mission list or command "
                         "answers, no message interval changes; a ground station's requests time out)")
    sp.add_argument("--speed", metavar="X", type=number_arg("X", 0, 1000), default=1.0,
                    help="x real time (default 1); 0 writes the --tlog as fast as possible, no network")
    sp.add_argument("--duration", metavar="S", type=number_arg("S", 0, 86400, lo_open=True, unit=" s"),
                    help="stream only the first S simulated seconds (default: the whole run)")
    sp.add_argument("--tlog", metavar="FILE", help="also write every packet to this .tlog (simulated time)")
    sp.add_argument("--imu-rate", metavar="HZ", type=number_arg("HZ", 0, 1000, lo_open=True, unit=" Hz"),
                    help="HIGHRES_IMU / HIL_SENSOR rate: the run's IMU rate divided by a whole number "
                         "(default: the run's IMU rate)")
    sp.add_argument("--nav-rate", metavar="HZ", type=number_arg("HZ", 0, 1000, lo_open=True, unit=" Hz"),
                    default=10.0,
                    help="rate of the navigation messages (attitude, position, HUD, estimator, errors), "
                         "the run's IMU rate divided by a whole number (default 10)")
    sp.add_argument("--hil", action="store_true",
                    help="also send HIL_SENSOR, HIL_GPS and HIL_STATE_QUATERNION (PX4 / ArduPilot input)")
    sp.add_argument("--hil-eph", choices=("dop", "cm"), default="dop",
                    help="HIL_GPS eph/epv: dop = HDOP/VDOP x 100 as the common set defines them "
                         "(ArduPilot, default); cm = 1-sigma accuracy in cm, as PX4 reads them")
    sp.add_argument("--platform", metavar="NAME", action="append",
                    help="add a single platform's solution as a further vehicle (repeatable; all for every "
                         "one): schuler (system 11), self_damped (12), gnss_damped (13), ekf (14), scalar (15)")
    sp.add_argument("--json", action="store_true", help="print the stream's report as JSON")
    return sp


def cmd_stream(a) -> int:
    """Stream a run directory (or a mission file, run first) as MAVLink 2; print the report."""
    from testbed.stream.link import DEFAULT_TARGET, check_link_options, parse_endpoint, parse_target
    from testbed.stream.run import check_speed, stream_run
    from testbed.stream.schedule import StreamConfig

    speed = check_speed(a.speed)
    for opt, given in (("--to", a.to is not None), ("--bind", a.bind is not None), ("--allow", bool(a.allow))):
        if speed == 0 and given:
            raise InputError(f"{opt}: --speed 0 writes only the .tlog (no network); drop {opt} or give a speed > 0")
    to = None if speed == 0 else (a.to or DEFAULT_TARGET)
    allow = list(a.allow or ())
    if to is not None:                   # a bad address fails before a mission is run
        check_link_options(parse_target(to), parse_endpoint(a.bind, "--bind") if a.bind is not None else None,
                           [parse_endpoint(x, "--allow") for x in allow])
    if a.tlog is not None:
        out_file(a.tlog, "--tlog", create_dir=False)
    cfg = StreamConfig(imu_rate_hz=a.imu_rate, nav_rate_hz=a.nav_rate, duration_s=a.duration, hil=a.hil,
                       hil_eph=a.hil_eph, platforms=tuple(a.platform or ()))
    src = mission_file(a.source)
    if src.is_dir():
        run_dir = src
    elif src.is_file() and src.suffix == ".toml":
        from testbed.pipeline import run_mission, write_run
        run_dir = default_run_dir(str(src), "book-mems", 1)       # run_mission's defaults
        r = run_mission(src, progress=progress(True),
                        before_flight=lambda: out_dir(run_dir, "SOURCE's run directory"))
        write_run(r, run_dir, nav_rate_hz=a.nav_rate)      # nav.parquet at the stream's nav rate
        print(f"ran {src} into {run_dir}", file=sys.stderr)
    else:
        raise InputError(f"{a.source}: not a run directory or a mission .toml file (allowed: a directory "
                         f"from testbed run --out DIR, a mission file such as missions/maneuvering.toml, or "
                         f"a shipped mission's name: {', '.join(mission_names())})")

    def ready(plan, link):
        names = ", ".join(f"{v.name} (system {v.sysid})" for v in plan.vehicles)
        where = f"to {link.target}" if link is not None else "into the .tlog only"
        heard = ""
        if link is not None:
            where += f" {'listening on' if link.target.kind.endswith('in') else 'from'} {link.local_address}"
            heard = (" (answering nothing: --read-only)" if a.read_only else
                     " (hearing only the peer" + (", " + ", ".join(allow) if allow else "") + ")")
        print(f"streaming {plan.info.get('mission', '')} {plan.t_end_s - plan.t_start_s:.1f} s, {len(plan)} packets "
              f"{where} at {speed:g}x{heard}: {names}", file=sys.stderr)

    def waiting(link):
        print(f"waiting for a peer on {link.target} (Ctrl-C to stop)", file=sys.stderr)

    _, rep = stream_run(run_dir, cfg, to=to, speed=speed, tlog=a.tlog, on_ready=ready, on_wait=waiting,
                        bind=a.bind, allow=allow, read_only=a.read_only)
    d = rep.as_dict()
    if a.json:
        print(json_text(d, default=str))
    else:
        late = (f"; lateness p50 {rep.late_p50_ms:.3f} ms, p99 {rep.late_p99_ms:.3f} ms, max {rep.late_max_ms:.2f} ms"
                if rep.late_p99_ms == rep.late_p99_ms else "")
        print(f"sent {rep.sent} of {rep.planned} packets ({rep.skipped} held back by a message interval) over "
              f"{rep.sim_s:.1f} simulated s in {rep.wall_s:.1f} s{late}")
        ignored = "".join(f", {k} x{v}" for k, v in sorted(rep.ignored_from.items()))
        print(f"inbound: {rep.inbound_packets} packets, {rep.inbound_bad} malformed, {rep.inbound_ignored} ignored "
              f"from others{ignored}; "
              + ("answered nothing (--read-only)" if rep.read_only else
                 "answered " + (", ".join(f"{k} x{v}" for k, v in sorted(rep.handled.items())) or "nothing")
                 + f" with {rep.replies} packets"))
        if a.tlog:
            print(f"wrote {a.tlog} ({rep.tlog_packets} packets)")
        if rep.closed:
            print(f"link closed: {rep.closed}", file=sys.stderr)
        if rep.interrupted:
            print(f"interrupted after {rep.sim_s:.1f} simulated s", file=sys.stderr)
    if rep.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_CHECK_FAILED if rep.closed else EXIT_OK
