"""Motion-mode labels from truth: segment type first, kinematics second.

Rules, in priority order, per sample (the master filter never sees these):

1. ``takeoff``  in a takeoff segment below ``TAKEOFF_AGL_M`` above ground;
2. ``landing``  in a landing segment below ``LANDING_AGL_M`` (approach, flare,
   roll-out), unless stopped;
3. ``ground``   weight on wheels otherwise;
4. ``maneuver`` pull-up, push-over and roll segments, or aggressive kinematics:
   |bank| > 35 deg, |roll rate| > 30 deg/s, or load factor off the level-turn
   value 1/cos(bank) by more than 0.3 g;
5. ``turn``     |bank| > 10 deg or |turn rate| > 3 deg/s;
6. ``climb`` / ``descent``  vertical speed beyond +/-1.5 m/s, held until it falls
   below 0.75 m/s (hysteresis); inside a climb or descent segment the 0.75 m/s
   figure also enters it (the segment says what is commanded, the kinematics
   confirm the sense: a 1.5 m/s commanded climb whose phugoid crossed the single
   1.5 m/s threshold was labelled in 2 s fragments, 175 of smooth-cruise's 185
   label runs shorter than 20 s);
7. ``cruise``   everything else.

A run of kinematic labels (4-7) shorter than ``MIN_RUN_S`` is merged into the
label before it, so a label does not flicker at a threshold.
"""

from __future__ import annotations

import numpy as np

from testbed.earth import G0_MPS2
from testbed.io.schema import MODES

TAKEOFF_AGL_M = 150.0
LANDING_AGL_M = 150.0
MANEUVER_BANK_DEG = 35.0
MANEUVER_ROLL_RATE_DPS = 30.0
MANEUVER_DN_G = 0.3
TURN_BANK_DEG = 10.0
TURN_RATE_DPS = 3.0
VERTICAL_MPS = 1.5
VERTICAL_EXIT_MPS = 0.75
MIN_RUN_S = 1.0


def label_modes(df, wow: np.ndarray, segment_types: list[str]) -> np.ndarray:
    """Mode label per truth row (strings from :data:`MODES`).

    ``df`` needs t_s, segment, roll_rad, yaw_rad, wx_radps, vd_mps, fz_mps2, agl_m,
    vn_mps, ve_mps; ``wow`` is weight-on-wheels per row.
    """
    return np.asarray(MODES, dtype=object)[label_mode_codes(df, wow, segment_types)]


def label_mode_codes(df, wow: np.ndarray, segment_types: list[str]) -> np.ndarray:
    """:func:`label_modes` as int8 codes into :data:`MODES` (no string per row)."""
    t = df["t_s"].to_numpy()
    seg_type = np.asarray(segment_types, dtype=object)[df["segment"].to_numpy()]
    roll = df["roll_rad"].to_numpy()
    dt = np.gradient(t) if len(t) > 1 else np.ones_like(t)
    turn_rate = np.gradient(np.unwrap(df["yaw_rad"].to_numpy())) / dt
    hdot = -df["vd_mps"].to_numpy()
    nz = -df["fz_mps2"].to_numpy() / G0_MPS2
    agl = df["agl_m"].to_numpy()
    gs = np.hypot(df["vn_mps"].to_numpy(), df["ve_mps"].to_numpy())

    code = np.full(len(t), MODES.index("cruise"), dtype=np.int8)
    code[_hysteresis(hdot, np.where(seg_type == "climb", VERTICAL_EXIT_MPS, VERTICAL_MPS),
                     VERTICAL_EXIT_MPS)] = MODES.index("climb")
    code[_hysteresis(-hdot, np.where(seg_type == "descent", VERTICAL_EXIT_MPS, VERTICAL_MPS),
                     VERTICAL_EXIT_MPS)] = MODES.index("descent")
    turn = (np.abs(roll) > np.radians(TURN_BANK_DEG)) | (np.abs(turn_rate) > np.radians(TURN_RATE_DPS))
    code[turn] = MODES.index("turn")
    cphi = np.maximum(np.cos(roll), 0.2)
    hard = ((np.abs(roll) > np.radians(MANEUVER_BANK_DEG))
            | (np.abs(df["wx_radps"].to_numpy()) > np.radians(MANEUVER_ROLL_RATE_DPS))
            | (np.abs(nz - 1.0 / cphi) > MANEUVER_DN_G))
    code[hard] = MODES.index("maneuver")
    code = _merge_short_runs(code, t, MIN_RUN_S)
    code[np.isin(seg_type, ("pullup", "pushover", "roll"))] = MODES.index("maneuver")

    code[wow] = MODES.index("ground")
    code[(seg_type == "takeoff") & (agl < TAKEOFF_AGL_M)] = MODES.index("takeoff")
    landing = (seg_type == "landing") & (agl < LANDING_AGL_M) & ~(wow & (gs < 1.0))
    code[landing] = MODES.index("landing")
    return code


def _hysteresis(x: np.ndarray, enter, leave: float) -> np.ndarray:
    """Per sample: True from a sample where x > ``enter`` (scalar or per sample) until the
    next where x < ``leave`` (< enter), False before the first entry."""
    on = x > enter
    off = x < leave
    idx = np.arange(len(x))
    last = np.maximum.accumulate(np.where(on | off, idx, -1))
    return (last >= 0) & on[np.maximum(last, 0)]


def _merge_short_runs(code: np.ndarray, t: np.ndarray, min_run_s: float) -> np.ndarray:
    """Relabel runs shorter than min_run_s with the label of the run before them."""
    if len(code) == 0:
        return code
    out = code.copy()
    edges = np.flatnonzero(np.diff(out)) + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [len(out)]))
    for k in range(1, len(starts)):
        a, b = starts[k], ends[k]
        if t[b - 1] - t[a] < min_run_s:
            out[a:b] = out[a - 1]
    return out
