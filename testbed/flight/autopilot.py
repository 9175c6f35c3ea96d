"""Autopilot: setpoints -> normalized control commands.

Cascaded loops, run at ``AP_RATE_HZ``:

lateral      heading -> bank -> roll rate -> aileron;   runway: heading -> rudder/nosewheel
longitudinal altitude -> climb rate -> load factor -> elevator  (load-factor inner loop with
             pitch-rate damping, so pull-ups and level turns are both "n commands");
             pitch mode: pitch error -> load factor (takeoff rotation, flare)
speed        airspeed -> throttle (PI with trim feed-forward), or a fixed throttle
yaw          lateral specific force -> rudder (ball centred) plus a washed-out yaw damper

Sign conventions (JSBSim, checked on c172x and the project airframes):
aileron + rolls right, elevator + pitches nose down, rudder + yaws left.
Gains are per airframe (:data:`GAINS`), scheduled with dynamic pressure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from testbed.earth import G0_MPS2
from testbed.rotations import wrap_pi_floor

AP_RATE_HZ = 50.0


@dataclass
class Setpoint:
    """What guidance asks for.  Angles rad, speeds m/s, altitudes m (ellipsoidal)."""
    lateral: str = "heading"        # heading | bank | roll_rate | runway
    heading_rad: float = 0.0
    bank_rad: float = 0.0           # bank command (mode bank) or bank limit (mode heading)
    roll_rate_radps: float = 0.0
    longitudinal: str = "altitude"  # altitude | vspeed | load_factor | pitch | ground
    alt_m: float = 0.0
    vs_mps: float = 0.0             # climb-rate command (vspeed) or limit (altitude)
    load_factor: float = 1.0
    pitch_rad: float = 0.0
    speed: str = "airspeed"         # airspeed | throttle
    tas_mps: float = 0.0
    throttle: float = 0.0
    brake: float = 0.0


@dataclass
class Gains:
    k_phi: float = 1.5        # roll-rate command per bank error, 1/s
    p_max_radps: float = math.radians(45)
    k_p: float = 0.6          # aileron per roll-rate error, 1/(rad/s)
    ki_p: float = 1.5
    k_psi: float = 0.35       # heading-loop bandwidth, 1/s (bank per heading error = k_psi V / g)
    k_h: float = 0.25         # climb-rate command per altitude error, 1/s
    k_hdot: float = 0.12      # load factor per climb-rate error, g/(m/s)
    ki_hdot: float = 0.01
    k_n: float = 0.6          # elevator per load-factor error, 1/g
    ki_n: float = 1.5
    k_q: float = 0.3          # elevator per pitch rate, 1/(rad/s)
    k_theta: float = 2.0      # load factor per pitch error, g/rad
    k_v: float = 0.08         # throttle per airspeed error, 1/(m/s)
    ki_v: float = 0.02
    k_ny: float = 1.0         # rudder per lateral specific force, 1/g
    ki_ny: float = 2.0
    k_r: float = 0.5          # yaw damper, rudder per rad/s
    k_steer: float = 2.0      # rudder per runway heading error, 1/rad
    k_steer_r: float = 1.0
    k_brake: float = 3.0      # differential brake per runway heading error, 1/rad
    q_ref_pa: float = 1700.0  # dynamic pressure the gains were tuned at


GAINS = {
    "c172x": Gains(),
    "tb-uav": Gains(q_ref_pa=250.0),
    "tb-aero": Gains(q_ref_pa=400.0, p_max_radps=math.radians(90)),
}


def heading_gain(g: "Gains", tas_mps: float) -> float:
    """Bank command per heading error (rad/rad) giving the heading loop bandwidth g.k_psi.

    A coordinated turn changes heading at g tan(bank) / V, so a fixed gain would make
    the loop faster (and less damped) as the aircraft slows down.
    """
    return g.k_psi * max(tas_mps, 5.0) / G0_MPS2


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


@dataclass
class Autopilot:
    """Stateful controller; call :meth:`update` at AP_RATE_HZ with the adapter's ``read_ap``."""
    gains: Gains
    elevator_trim: float = 0.0
    throttle_trim: float = 0.5
    aileron_trim: float = 0.0
    rudder_trim: float = 0.0
    dt_s: float = 1.0 / AP_RATE_HZ
    _i_p: float = 0.0
    _i_n: float = 0.0
    _i_hdot: float = 0.0
    _i_v: float = 0.0
    _i_ny: float = 0.0
    _r_lp: float = 0.0
    last_cmd: dict = field(default_factory=dict)

    def reset_integrators(self) -> None:
        self._i_p = self._i_n = self._i_hdot = self._i_v = self._i_ny = 0.0

    def update(self, s: dict, sp: Setpoint) -> tuple[float, float, float, float, float, float]:
        """Return (aileron, elevator, rudder, throttle, brake, diff_brake), normalized."""
        g = self.gains
        dt = self.dt_s
        # Control power grows with dynamic pressure: scale the surface gains by q_ref/q.
        sched = _clamp(g.q_ref_pa / max(s["qbar_pa"], 0.1 * g.q_ref_pa), 0.4, 4.0)
        phi, theta = s["roll_rad"], s["pitch_rad"]
        mass = s["mass_kg"]
        nz = -s["fbz_n"] / (mass * G0_MPS2)
        ny = s["fby_n"] / (mass * G0_MPS2)

        # ---- lateral
        if sp.lateral == "runway":
            err = wrap_pi_floor(sp.heading_rad - s["yaw_rad"])
            aileron = self.aileron_trim - 0.5 * phi
            rudder_steer = -(g.k_steer * err - g.k_steer_r * s["r_radps"])
            steer = _clamp(g.k_brake * (err - g.k_steer_r * s["r_radps"]), -1.0, 1.0)
        else:
            if sp.lateral == "roll_rate":
                p_cmd = sp.roll_rate_radps
            else:
                if sp.lateral == "heading":
                    err = wrap_pi_floor(sp.heading_rad - s["yaw_rad"])
                    phi_cmd = _clamp(heading_gain(g, s["tas_mps"]) * err, -sp.bank_rad, sp.bank_rad)
                else:
                    phi_cmd = sp.bank_rad
                p_cmd = _clamp(g.k_phi * wrap_pi_floor(phi_cmd - phi), -g.p_max_radps, g.p_max_radps)
            e_p = p_cmd - s["p_radps"]
            self._i_p = _clamp(self._i_p + g.ki_p * e_p * dt * sched, -0.5, 0.5)
            aileron = self.aileron_trim + g.k_p * sched * e_p + self._i_p
            rudder_steer = 0.0
            steer = 0.0

        # ---- yaw: centre the ball, damp the Dutch roll (washout keeps steady turns free)
        self._r_lp += (s["r_radps"] - self._r_lp) * dt / 2.0
        if s["wow"] > 0.5:
            self._i_ny = 0.0
            rudder = self.rudder_trim + rudder_steer
        else:
            self._i_ny = _clamp(self._i_ny + g.ki_ny * ny * dt, -0.6, 0.6)
            rudder = self.rudder_trim + g.k_ny * ny + self._i_ny + g.k_r * sched * (s["r_radps"] - self._r_lp)

        # ---- longitudinal
        cphi = max(math.cos(phi), 0.2)
        if sp.longitudinal == "ground":
            n_cmd = None
            elevator = self.elevator_trim
        else:
            if sp.longitudinal in ("altitude", "vspeed"):
                if sp.longitudinal == "altitude":
                    hdot_cmd = _clamp(g.k_h * (sp.alt_m - s["alt_m"]), -sp.vs_mps, sp.vs_mps)
                else:
                    hdot_cmd = sp.vs_mps
                e_h = hdot_cmd - s["hdot_mps"]
                self._i_hdot = _clamp(self._i_hdot + g.ki_hdot * e_h * dt, -0.5, 0.5)
                n_cmd = 1.0 / cphi + g.k_hdot * e_h + self._i_hdot
            elif sp.longitudinal == "load_factor":
                n_cmd = sp.load_factor
            else:  # pitch
                n_cmd = math.cos(theta) / cphi + g.k_theta * wrap_pi_floor(sp.pitch_rad - theta)
            e_n = n_cmd - nz
            self._i_n = _clamp(self._i_n + g.ki_n * e_n * dt * sched, -1.0, 1.0)
            elevator = self.elevator_trim - (g.k_n * sched * e_n + self._i_n) + g.k_q * sched * s["q_radps"]

        # ---- speed
        if sp.speed == "airspeed":
            e_v = sp.tas_mps - s["tas_mps"]
            self._i_v = _clamp(self._i_v + g.ki_v * e_v * dt, -1.0, 1.0)
            throttle = self.throttle_trim + g.k_v * e_v + self._i_v
        else:
            throttle = sp.throttle
        cmd = (_clamp(aileron, -1, 1), _clamp(elevator, -1, 1), _clamp(rudder, -1, 1),
               _clamp(throttle, 0, 1), _clamp(sp.brake, 0, 1), steer)
        # Anti-windup: stop integrating a loop whose actuator is saturated.
        if cmd[3] != throttle and sp.speed == "airspeed":
            self._i_v -= g.ki_v * e_v * dt
        return cmd
