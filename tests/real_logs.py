"""The public flight logs ``testbed replay`` is checked on, and where to find them.

The logs are third-party data: each entry names its source (repository, path, commit), its
licence and what it is; a local copy is accepted only when its SHA-256 matches, so a test or
the agreement table (``bench/replay_agreement.py``) never runs on some other file of the same
name.  They are looked for in, in order: ``$TESTBED_REAL_LOGS`` (a directory), the
repository's ``tests/data``, and a ``real-logs`` folder of the ``shared/`` directory beside
the repository or one level up (where a workplace keeps data that is not committed).

Trimmed copies keep every value of the source bit-identical: ULogs through
``tests/data/trim_ulog.py`` (the topics and fields the reader needs), a DataFlash log cut at
a message boundary (its first bytes, whole messages only).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]          # the repository (tests/..)


@dataclass(frozen=True)
class RealLog:
    """One public log: file name, SHA-256 of the (trimmed) file, where it comes from, its
    licence, the airframe, and what a replay of it is expected to do."""
    name: str
    sha256: str
    source: str
    licence: str
    airframe: str
    what: str


REAL_LOGS = {r.name: r for r in (
    RealLog("px4_sitl_events.ulg", "f585ff23bbe0e8813e60bb36c65f9f4f533d40e5f61d450e5080bcb5e286cdb0",
            "PX4/pyulog test/sample_px4_events.ulg at 3cf17793f14709713ab297d3743314c658874068, "
            "trimmed with tests/data/trim_ulog.py", "BSD-3-Clause (tests/data/pyulog-LICENSE.md)",
            "PX4 SITL multirotor (simulated)", "31 s on the ground, sensor_combined 250 Hz, GPS, EKF2 solution"),
    RealLog("px4_auav_x21_no_gps.ulg", "241b809740e2956879dd8291ceb835cc0ebd5694c918be664619729cc5e2bab0",
            "PX4/pyulog test/sample.ulg at 3cf17793f14709713ab297d3743314c658874068 (sha256 81952e60...a558), "
            "trimmed with tests/data/trim_ulog.py", "BSD-3-Clause (tests/data/pyulog-LICENSE.md)",
            "AUAV-X2.1 autopilot on a multirotor (real hardware)",
            "69 s flight, sensor_combined 248 Hz, EKF2 attitude at 94 Hz, no GPS: an attitude-only replay"),
    RealLog("px4_sitl_quad_gps.ulg", "10209bb1d8b5621f902782b9c995826b01585d72f9bdc46d1f76e22c2c7d35ea",
            "Auterion/px4-ulog-rs tests/fixtures/6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg at "
            "a11df05aef8b1ff0b442165951909751557d7dc4 (sha256 0cad4d29...241d; a Flight Review log), trimmed "
            "with tests/data/trim_ulog.py", "MIT (the repository's LICENSE)",
            "PX4 SITL quadrotor (simulated, PX4 v1.8)",
            "28.6 s on the ground, sensor_combined 170 Hz, GPS 10 Hz, EKF2 solution"),
    RealLog("px4_fmu_v3_imu_10hz.ulg", "d02e2cebb436341598919c99bf5004b214638b542c3e555c9ddfe50924e186a3",
            "Auterion/px4-ulog-rs tests/fixtures/esc_status_log.ulg at a11df05aef8b1ff0b442165951909751557d7dc4 "
            "(sha256 471f4af4...e860), trimmed with tests/data/trim_ulog.py", "MIT (the repository's LICENSE)",
            "Pixhawk (PX4_FMU_V3) on a multirotor (real hardware)",
            "44 s, the default logging profile: sensor_combined at 9.6 Hz, refused (too slow)"),
    RealLog("arducopter_sitl_imu_25hz.bin", "d6e2ae63bd7760f6d3d1a170871d182dabc6a1849ee48da059b675b8937c3e6a",
            "YuYongJu/drone-swarm-orchestrator logs/00000001.BIN at 22869dcdfe698de7f5770de55ba554ed3d006d14 "
            "(sha256 8471c342...95ad), its first 1000051 bytes (whole messages)", "MIT (the repository's LICENSE)",
            "ArduCopter V4.8.0-dev SITL (simulated; a log written by ArduPilot itself)",
            "IMU logged at 25 Hz, refused (too slow)"),
)}


def search_dirs() -> list[Path]:
    """Where the logs are looked for (module docstring), in order."""
    dirs = [Path(os.environ["TESTBED_REAL_LOGS"])] if os.environ.get("TESTBED_REAL_LOGS") else []
    return dirs + [REPO / "tests" / "data", REPO.parent / "shared" / "real-logs",
                   REPO.parent.parent / "shared" / "real-logs"]


def find_real_log(name: str) -> Path | None:
    """The first copy of log ``name`` whose SHA-256 matches (any copy of one without a
    recorded digest), or None."""
    from testbed.replay import _sha256
    log = REAL_LOGS[name]
    for d in search_dirs():
        p = d / name
        if p.is_file() and _sha256(p) == log.sha256:
            return p
    return None
