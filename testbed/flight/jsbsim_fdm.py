"""The JSBSim adapter: the only module that sees feet, slugs and property names.

Everything leaving this module is SI (m, s, rad, N, kg).  The state the truth
generator needs at every JSBSim step (inertial position and velocity, Euler
angles w.r.t. geodetic NED, geodetic latitude, Earth rotation angle, ...) is
read through pre-resolved property nodes into one float64 row per step, with
the column order of :data:`STATE_COLS`.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
from pathlib import Path

import numpy as np

from testbed.earth import FT_M

SLUG_KG = 14.593902937
LBF_N = 4.4482216152605
PSF_PA = 47.880258980336
LB_KG = 0.45359237

# (column name, JSBSim property, factor to SI).  Order is the row layout.
# Read at every JSBSim step: the inertial states the increments are differenced from.
_STEP_PROPS = (
    ("ri_x_m", "position/eci-x-ft", FT_M),
    ("ri_y_m", "position/eci-y-ft", FT_M),
    ("ri_z_m", "position/eci-z-ft", FT_M),
    ("vi_x_mps", "velocities/eci-x-fps", FT_M),
    ("vi_y_mps", "velocities/eci-y-fps", FT_M),
    ("vi_z_mps", "velocities/eci-z-fps", FT_M),
    ("roll_rad", "attitude/phi-rad", 1.0),
    ("pitch_rad", "attitude/theta-rad", 1.0),
    ("yaw_rad", "attitude/psi-rad", 1.0),
    ("lat_geod_rad", "position/lat-geod-rad", 1.0),
    ("lon_rad", "position/long-gc-rad", 1.0),
    ("epa_rad", "position/epa-rad", 1.0),
)
# Read only at IMU sample steps: instantaneous rates, forces and air data.
_SAMPLE_PROPS = (
    ("wx_radps", "velocities/pi-rad_sec", 1.0),
    ("wy_radps", "velocities/qi-rad_sec", 1.0),
    ("wz_radps", "velocities/ri-rad_sec", 1.0),
    ("fbx_n", "forces/fbx-total-lbs", LBF_N),
    ("fby_n", "forces/fby-total-lbs", LBF_N),
    ("fbz_n", "forces/fbz-total-lbs", LBF_N),
    ("mass_kg", "inertia/mass-slugs", SLUG_KG),
    ("pressure_alt_m", "atmosphere/pressure-altitude", FT_M),
    ("static_pressure_pa", "atmosphere/P-psf", PSF_PA),
    ("tas_mps", "velocities/vtrue-fps", FT_M),
    ("wind_n_mps", "atmosphere/total-wind-north-fps", FT_M),
    ("wind_e_mps", "atmosphere/total-wind-east-fps", FT_M),
    ("wind_d_mps", "atmosphere/total-wind-down-fps", FT_M),
    ("agl_m", "position/h-agl-ft", FT_M),
    ("wow", "gear/wow", 1.0),
)
STEP_COLS = tuple(c for c, _, _ in _STEP_PROPS)
SAMPLE_COLS = tuple(c for c, _, _ in _SAMPLE_PROPS)
STEP_INDEX = {c: i for i, c in enumerate(STEP_COLS)}
SAMPLE_INDEX = {c: i for i, c in enumerate(SAMPLE_COLS)}
STEP_FACTORS = np.array([f for _, _, f in _STEP_PROPS])
SAMPLE_FACTORS = np.array([f for _, _, f in _SAMPLE_PROPS])

# What the autopilot reads at its own rate, SI.
_AP_PROPS = (
    ("roll_rad", "attitude/phi-rad", 1.0),
    ("pitch_rad", "attitude/theta-rad", 1.0),
    ("yaw_rad", "attitude/psi-rad", 1.0),
    ("p_radps", "velocities/p-rad_sec", 1.0),
    ("q_radps", "velocities/q-rad_sec", 1.0),
    ("r_radps", "velocities/r-rad_sec", 1.0),
    ("alt_m", "position/geod-alt-ft", FT_M),
    ("agl_m", "position/h-agl-ft", FT_M),
    ("hdot_mps", "velocities/h-dot-fps", FT_M),
    ("tas_mps", "velocities/vtrue-fps", FT_M),
    ("gs_mps", "velocities/vg-fps", FT_M),
    ("vn_mps", "velocities/v-north-fps", FT_M),
    ("ve_mps", "velocities/v-east-fps", FT_M),
    ("qbar_pa", "aero/qbar-psf", PSF_PA),
    ("alpha_rad", "aero/alpha-rad", 1.0),
    ("beta_rad", "aero/beta-rad", 1.0),
    ("fbx_n", "forces/fbx-total-lbs", LBF_N),
    ("fby_n", "forces/fby-total-lbs", LBF_N),
    ("fbz_n", "forces/fbz-total-lbs", LBF_N),
    ("mass_kg", "inertia/mass-slugs", SLUG_KG),
    ("lat_rad", "position/lat-geod-rad", 1.0),
    ("lon_rad", "position/long-gc-rad", 1.0),
    ("wow", "gear/wow", 1.0),
    ("fuel_kg", "propulsion/total-fuel-lbs", LB_KG),
    ("wind_d_mps", "atmosphere/total-wind-down-fps", FT_M),
)
AP_COLS = tuple(c for c, _, _ in _AP_PROPS)

_TURBULENCE_SEVERITY = {"none": 0, "light": 3, "moderate": 4, "severe": 6}


def _bundled_root() -> Path:
    import jsbsim
    return Path(jsbsim.get_default_root_dir())


def _flush_c_stdout() -> None:
    """Flush C stdio (std::cout is synced with it), so JSBSim text goes where fd 1 points now."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def _quiet_stdout():
    """JSBSim prints its banner and trim reports to fd 1; keep the CLI output (--json) clean."""
    try:
        fd = os.dup(1)
    except OSError:  # no real fd 1 (some test runners): nothing to hide
        yield
        return
    sys.stdout.flush()
    try:
        # JSBSim's Python binding may route std::cout through sys.stdout, or write fd 1
        # directly: silence both.
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(null):
            os.dup2(null.fileno(), 1)
            yield
            _flush_c_stdout()
    finally:
        os.dup2(fd, 1)
        os.close(fd)


class JSBSimFDM:
    """One JSBSim instance for one airframe, stepped at ``sim_rate_hz``.

    Parameters
    ----------
    model : JSBSim model name (``c172x``, ``tb-uav``, ...).
    xml_dir : directory holding ``<model>/<model>.xml`` for a project airframe,
        or None for one bundled with JSBSim.
    sim_rate_hz : JSBSim integration rate, Hz.
    seed : turbulence random seed (JSBSim ``simulation/randomseed``).
    """

    def __init__(self, model: str, xml_dir: Path | None, sim_rate_hz: float, seed: int = 0):
        import jsbsim

        self.model = model
        self.dt_s = 1.0 / sim_rate_hz
        with _quiet_stdout():
            self.fdm = jsbsim.FGFDMExec(str(_bundled_root()))
            self.fdm.set_debug_level(0)
            if xml_dir is not None:
                xml_dir = Path(xml_dir)
                self.fdm.set_aircraft_path(str(xml_dir))
                engines = xml_dir / model / "Engines"
                if engines.is_dir():
                    self.fdm.set_engine_path(str(engines))
            if not self.fdm.load_model(model):
                raise RuntimeError(f"JSBSim could not load aircraft model '{model}'")
        self.fdm.set_dt(self.dt_s)
        # Seed before run_ic so the turbulence generator is reproducible.
        self.fdm["simulation/randomseed"] = int(seed) % (2**31 - 1)
        pm = self.fdm.get_property_manager()
        self._step_nodes = [pm.get_node(p) for _, p, _ in _STEP_PROPS]
        self._sample_nodes = [pm.get_node(p) for _, p, _ in _SAMPLE_PROPS]
        self._ap_nodes = [pm.get_node(p) for _, p, _ in _AP_PROPS]
        self._ap_factors = np.array([f for _, _, f in _AP_PROPS])
        self._ctrl = {name: pm.get_node(p) for name, p in (
            ("aileron", "fcs/aileron-cmd-norm"),
            ("elevator", "fcs/elevator-cmd-norm"),
            ("rudder", "fcs/rudder-cmd-norm"),
            ("throttle", "fcs/throttle-cmd-norm"),
            ("left_brake", "fcs/left-brake-cmd-norm"),
            ("right_brake", "fcs/right-brake-cmd-norm"),
            ("gust_n", "atmosphere/gust-north-fps"),
            ("gust_e", "atmosphere/gust-east-fps"),
            ("gust_d", "atmosphere/gust-down-fps"),
        )}

    # ------------------------------------------------------------------ set-up
    def initialize(self, *, lat_rad: float, lon_rad: float, alt_m: float, ground_alt_m: float,
                   heading_rad: float, tas_mps: float, on_ground: bool, gear_agl_m: float,
                   throttle: float, wind_ned_mps=(0.0, 0.0, 0.0)) -> None:
        """Set the initial condition, start the engine and trim (airborne) or settle (ground).

        The aircraft starts trimmed at ``tas_mps`` through the air mass it flies in
        (mean wind ``wind_ned_mps``, the direction it blows toward).
        """
        f = self.fdm
        wn, we, wd = wind_ned_mps
        f["ic/terrain-elevation-ft"] = ground_alt_m / FT_M
        f["ic/lat-geod-rad"] = lat_rad
        f["ic/long-gc-rad"] = lon_rad
        f["ic/psi-true-rad"] = heading_rad
        if on_ground:
            f["ic/h-agl-ft"] = gear_agl_m / FT_M
            f["ic/vt-fps"] = 0.0
            f["ic/theta-rad"] = 0.0
            f["ic/phi-rad"] = 0.0
        else:
            f["ic/h-agl-ft"] = (alt_m - ground_alt_m) / FT_M
            # JSBSim's IC keeps the ground velocity when the wind is set after it, so give
            # the ground velocity = air velocity along the heading + wind, then the wind:
            # the trim then holds tas_mps through the air (checked for head-, tail- and
            # crosswinds).
            f["ic/vn-fps"] = (tas_mps * math.cos(heading_rad) + wn) / FT_M
            f["ic/ve-fps"] = (tas_mps * math.sin(heading_rad) + we) / FT_M
            f["ic/vd-fps"] = 0.0
        # The trim re-applies the IC, so the horizontal wind goes through it too;
        # ic/vw-dir-deg is the direction the wind blows toward (270 gives wind-east = -mag).
        f["ic/vw-mag-fps"] = math.hypot(wn, we) / FT_M
        f["ic/vw-dir-deg"] = math.degrees(math.atan2(we, wn)) % 360.0
        with _quiet_stdout():
            if not f.run_ic():
                raise RuntimeError("JSBSim run_ic failed")
            # The engine must run before trimming ("udot doesn't appear to be trimmable").
            f["propulsion/set-running"] = -1
            f["fcs/mixture-cmd-norm"] = 1.0
            f["propulsion/magneto_cmd"] = 3
            f["fcs/throttle-cmd-norm"] = 0.0 if on_ground else throttle
            if on_ground:
                f["fcs/left-brake-cmd-norm"] = 1.0
                f["fcs/right-brake-cmd-norm"] = 1.0
                self._settle_on_gear()
            else:
                f["simulation/do_simple_trim"] = 1
        if not on_ground and not f["simulation/trim-completed"] >= 1:
            raise RuntimeError("JSBSim trim did not converge")
        self.set_wind(wn, we, wd)

    def _settle_on_gear(self, max_s: float = 60.0, rest_mps: float = 1e-6, rest_radps: float = 1e-7) -> None:
        """Step (brakes on, idle) until the aircraft rests on its compressed gear.

        The IC places it at gear height with the struts uncompressed; without this the first
        seconds of truth would show it sinking and rocking onto the gear (0.1 m/s).
        """
        f = self.fdm
        for k in range(int(max_s / self.dt_s)):
            f.run()
            if k % 100 == 99:
                v = math.hypot(f["velocities/vg-fps"], f["velocities/h-dot-fps"]) * FT_M
                w = math.sqrt(f["velocities/p-rad_sec"] ** 2 + f["velocities/q-rad_sec"] ** 2
                              + f["velocities/r-rad_sec"] ** 2)
                if v < rest_mps and w < rest_radps:
                    return

    def set_wind(self, north_mps: float, east_mps: float, down_mps: float) -> None:
        """Mean wind, NED, m/s (the direction it blows toward)."""
        self.fdm["atmosphere/wind-north-fps"] = north_mps / FT_M
        self.fdm["atmosphere/wind-east-fps"] = east_mps / FT_M
        self.fdm["atmosphere/wind-down-fps"] = down_mps / FT_M

    def set_turbulence(self, severity: str, wind_at_6m_mps: float) -> None:
        """JSBSim MIL-F-8785C Tustin turbulence: severity none|light|moderate|severe."""
        level = _TURBULENCE_SEVERITY[severity]
        self.fdm["atmosphere/turb-type"] = 3 if level else 0
        self.fdm["atmosphere/turbulence/milspec/severity"] = level
        self.fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = wind_at_6m_mps / FT_M

    def set_gust(self, north_mps: float, east_mps: float, down_mps: float) -> None:
        self._ctrl["gust_n"].set_double_value(north_mps / FT_M)
        self._ctrl["gust_e"].set_double_value(east_mps / FT_M)
        self._ctrl["gust_d"].set_double_value(down_mps / FT_M)

    # ---------------------------------------------------------------- stepping
    def step(self) -> None:
        self.fdm.run()

    def read_step(self) -> list[float]:
        """Raw :data:`STEP_COLS` row (JSBSim units); scale blocks with :data:`STEP_FACTORS`."""
        return [n.get_double_value() for n in self._step_nodes]

    def read_sample(self) -> list[float]:
        """Raw :data:`SAMPLE_COLS` row (JSBSim units); scale with :data:`SAMPLE_FACTORS`."""
        return [n.get_double_value() for n in self._sample_nodes]

    def read_ap(self) -> dict[str, float]:
        """Autopilot inputs, SI, keyed by :data:`AP_COLS`."""
        vals = [n.get_double_value() for n in self._ap_nodes]
        return {c: v * k for c, v, k in zip(AP_COLS, vals, self._ap_factors)}

    def set_controls(self, aileron: float, elevator: float, rudder: float, throttle: float,
                     brake: float = 0.0, diff_brake: float = 0.0) -> None:
        """Normalized commands: surfaces -1..1, throttle and brake 0..1.

        ``diff_brake`` (-1..1) steers on the ground by differential braking, + brakes the
        right wheel (yaw right).  Nosewheel steering is not used: some bundled airframes'
        autopilot systems (c172x: systems/Autopilot.xml) take over fcs/steer-cmd-norm.
        """
        c = self._ctrl
        c["aileron"].set_double_value(aileron)
        c["elevator"].set_double_value(elevator)
        c["rudder"].set_double_value(rudder)
        c["throttle"].set_double_value(throttle)
        c["left_brake"].set_double_value(min(1.0, brake + max(0.0, -diff_brake)))
        c["right_brake"].set_double_value(min(1.0, brake + max(0.0, diff_brake)))

    def set_fuel_kg(self, kg: float) -> None:
        """Put ``kg`` of fuel on board, shared over the tanks as they are loaded (tests)."""
        pm = self.fdm.get_property_manager()
        tanks = []
        while pm.hasNode(f"propulsion/tank[{len(tanks)}]/contents-lbs"):
            tanks.append(f"propulsion/tank[{len(tanks)}]/contents-lbs")
        now = [self.fdm[p] for p in tanks]
        for p, c in zip(tanks, now):
            self.fdm[p] = kg / LB_KG * (c / sum(now) if sum(now) > 0 else 1.0 / len(tanks))

    def pitch_trim(self) -> float:
        """Pitch trim left by JSBSim's trim (normalized), for the autopilot's integrator start."""
        return self.fdm["fcs/pitch-trim-cmd-norm"]

    def elevator_cmd(self) -> float:
        return self.fdm["fcs/elevator-cmd-norm"]

    def throttle_cmd(self) -> float:
        return self.fdm["fcs/throttle-cmd-norm"]

    def aileron_cmd(self) -> float:
        return self.fdm["fcs/aileron-cmd-norm"]

    def rudder_cmd(self) -> float:
        return self.fdm["fcs/rudder-cmd-norm"]

