"""Run-directory Parquet I/O, KF-GINS text formats, export and the flight plot."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from helpers import synthetic_truth
from testbed.errors import InputError
from testbed.io import kfgins
from testbed.io.export import export_run
from testbed.io.rundir import read_truth, write_truth
from testbed.io.schema import (DTHETA_COLS, DV_COLS, MODES, RPY_COLS, TRUTH_COLS, TRUTH_FLOAT_COLS,
                               TRUTH_UNITS, VEL_COLS)


@pytest.fixture
def flight():
    return synthetic_truth()


@pytest.fixture
def run_dir(tmp_path, flight):
    df, meta = flight
    d = tmp_path / "run"
    write_truth(d, df, meta)
    return d


# --- Parquet run directory -------------------------------------------------------

def test_parquet_round_trip_bit_identical(run_dir, flight):
    df, meta = flight
    assert 300 <= len(df) <= 1000
    back, meta_back = read_truth(run_dir)
    assert list(back.columns) == TRUTH_COLS
    for c in TRUTH_FLOAT_COLS:
        assert back[c].dtype == np.float64
        assert np.array_equal(back[c].to_numpy(), df[c].to_numpy()), c
    assert np.array_equal(back["segment"].to_numpy(), df["segment"].to_numpy())
    assert back["segment"].dtype == np.int64
    assert np.array_equal(back["mode"].astype(str).to_numpy(), df["mode"].astype(str).to_numpy())
    assert list(back["mode"].cat.categories) == list(MODES)
    assert meta_back == meta
    assert not [p for p in run_dir.iterdir() if p.name.startswith(".")], "temp file left behind"


def test_parquet_units_and_dictionary_mode(run_dir):
    schema = pq.read_schema(run_dir / "truth.parquet")
    for c in TRUTH_COLS:
        field = schema.field(c)
        assert field.metadata is not None, c
        assert field.metadata[b"unit"].decode() == TRUTH_UNITS[c]
    assert TRUTH_UNITS["fx_mps2"] == "m/s^2" and TRUTH_UNITS["static_pressure_pa"] == "Pa"
    import pyarrow as pa
    assert pa.types.is_dictionary(schema.field("mode").type)
    assert pq.ParquetFile(run_dir / "truth.parquet").metadata.row_group(0).column(
        TRUTH_COLS.index("mode")).encodings.__contains__("RLE_DICTIONARY")


def _write_raw(run_dir, df):
    """Write a (possibly bad) table with plain pyarrow, bypassing write_truth's checks."""
    import pyarrow as pa
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), run_dir / "truth.parquet")


def test_read_truth_nan(run_dir, flight):
    df = flight[0].copy()
    df.loc[123, "alt_m"] = np.nan
    _write_raw(run_dir, df)
    with pytest.raises(InputError) as e:
        read_truth(run_dir)
    msg = str(e.value)
    assert "truth.parquet" in msg and "alt_m" in msg and f"{df.t_s[123]:.6f}" in msg


def test_read_truth_columns(run_dir, flight):
    """columns=: those (t_s always) in TRUTH_COLS order, the values of the whole table."""
    full, meta = read_truth(run_dir)
    sub, meta2 = read_truth(run_dir, columns=["mode", "lat_rad", "yaw_rad"])
    assert list(sub.columns) == ["t_s", "lat_rad", "yaw_rad", "mode"] and meta2 == meta
    pd.testing.assert_frame_equal(sub, full[list(sub.columns)])
    with pytest.raises(ValueError, match="columns not in TRUTH_COLS: \\['lat_deg'\\]"):
        read_truth(run_dir, columns=["lat_deg"])


def test_read_truth_stored_types_checked(run_dir, flight):
    """A file in the types write_truth writes (read column by column) is checked like any
    other: a NaN in a column read is named with its time; a column not read is not checked."""
    from testbed.io.rundir import _to_table
    df = flight[0].copy()
    df.loc[77, "tas_mps"] = np.nan
    pq.write_table(_to_table(df), run_dir / "truth.parquet")
    with pytest.raises(InputError, match=f"column tas_mps is nan at t_s={df.t_s[77]:.6f} s, row 77"):
        read_truth(run_dir)
    sub, _ = read_truth(run_dir, columns=["lat_rad"])
    assert len(sub) == len(df) and np.array_equal(sub["lat_rad"].to_numpy(), df["lat_rad"].to_numpy())


def test_read_truth_backwards_time(run_dir, flight):
    df = flight[0].copy()
    t = df["t_s"].to_numpy().copy()
    t[200] = t[198]
    df["t_s"] = t
    _write_raw(run_dir, df)
    with pytest.raises(InputError) as e:
        read_truth(run_dir)
    msg = str(e.value)
    assert "truth.parquet" in msg and "t_s" in msg and f"{t[200]:.6f}" in msg and "row 200" in msg


def test_read_truth_missing_column(run_dir, flight):
    _write_raw(run_dir, flight[0].drop(columns=["tas_mps", "qz"]))
    with pytest.raises(InputError, match=r"truth\.parquet.*missing column.*qz.*tas_mps"):
        read_truth(run_dir)


def test_read_truth_unknown_mode_and_missing_dir(run_dir, flight, tmp_path):
    df = flight[0].copy()
    df["mode"] = df["mode"].astype(object)
    df.loc[50, "mode"] = "hover"
    _write_raw(run_dir, df)
    with pytest.raises(InputError, match=r"mode.*'hover'.*t_s=1\.000000"):
        read_truth(run_dir)
    with pytest.raises(InputError, match="not found"):
        read_truth(tmp_path / "nowhere")


def test_write_truth_refuses_bad_table(tmp_path, flight):
    df = flight[0].copy()
    df.loc[5, "vn_mps"] = np.inf
    with pytest.raises(ValueError, match="vn_mps"):
        write_truth(tmp_path / "r", df, flight[1])
    assert not (tmp_path / "r" / "truth.parquet").exists()


# --- KF-GINS text formats --------------------------------------------------------

def test_kfgins_imu_round_trip_and_columns(tmp_path, flight):
    df, meta = flight
    sow = meta["gps_sow_s"] + df["t_s"].to_numpy()
    dth, dv = df[DTHETA_COLS].to_numpy(), df[DV_COLS].to_numpy()
    p = kfgins.write_imu(tmp_path / "imu.txt", sow, dth, dv)
    back = kfgins.read_imu(p)
    assert np.max(np.abs(back.t_gps_sow_s - sow)) < 1e-9
    assert np.max(np.abs(back.dtheta_rad - dth)) < 1e-12
    assert np.max(np.abs(back.dv_mps - dv)) < 1e-12
    assert np.array_equal(back.dtheta_rad, dth) and np.array_equal(back.dv_mps, dv)
    lines = p.read_text().splitlines()
    assert len(lines) == len(df) and all(line.strip() for line in lines)
    k = 150                                       # inside the turn: non-zero increments
    fields = [float(x) for x in lines[k].split()]
    assert len(fields) == 7
    assert fields[0] == pytest.approx(sow[k], abs=1e-9)
    assert fields[1:4] == pytest.approx(list(dth[k]), abs=1e-15)
    assert fields[4:7] == pytest.approx(list(dv[k]), abs=1e-15)
    assert fields[3] > 0 and fields[6] < 0        # yaw increment > 0 in a right turn; dv_z ~ -g dt


def test_kfgins_nav_round_trip_and_columns(tmp_path, flight):
    df, meta = flight
    sow = meta["gps_sow_s"] + df["t_s"].to_numpy()
    v, rpy = df[VEL_COLS].to_numpy(), df[RPY_COLS].to_numpy()
    p = kfgins.write_nav(tmp_path / "truth.nav", meta["gps_week"], sow, df.lat_rad, df.lon_rad,
                         df.alt_m, v, rpy)
    nav = kfgins.read_nav(p)
    assert np.all(nav.gps_week == meta["gps_week"])
    assert np.max(np.abs(nav.sow_s - sow)) < 1e-9
    deg_tol = np.radians(1e-9)
    assert np.max(np.abs(nav.lat_rad - df.lat_rad.to_numpy())) < deg_tol
    assert np.max(np.abs(nav.lon_rad - df.lon_rad.to_numpy())) < deg_tol
    assert np.max(np.abs(nav.rpy_rad - rpy)) < deg_tol
    assert np.max(np.abs(nav.alt_m - df.alt_m.to_numpy())) < 1e-8
    assert np.max(np.abs(nav.v_ned_mps - v)) < 1e-8
    k = 200
    f = [float(x) for x in p.read_text().splitlines()[k].split()]
    assert len(f) == 11
    expect = [meta["gps_week"], sow[k], np.degrees(df.lat_rad[k]), np.degrees(df.lon_rad[k]),
              df.alt_m[k], *v[k], *np.degrees(rpy[k])]
    assert f == pytest.approx(expect, abs=1e-8)
    assert f[8] == pytest.approx(30.0, abs=1e-9)  # roll column in degrees, in the turn


def test_kfgins_gnss_round_trip_and_columns(tmp_path, flight):
    df, meta = flight
    sub = df.iloc[::50]
    sow = meta["gps_sow_s"] + sub.t_s.to_numpy()
    sig = np.tile([0.5, 0.6, 1.5], (len(sub), 1))
    p = kfgins.write_gnss(tmp_path / "gnss.txt", sow, sub.lat_rad, sub.lon_rad, sub.alt_m, sig)
    g = kfgins.read_gnss(p)
    assert np.max(np.abs(g.sow_s - sow)) < 1e-9
    assert np.max(np.abs(g.lat_rad - sub.lat_rad.to_numpy())) < np.radians(1e-9)
    assert np.max(np.abs(g.sigma_ned_m - sig)) < 1e-9
    f = [float(x) for x in p.read_text().splitlines()[1].split()]
    assert len(f) == 7 and f[4:] == pytest.approx([0.5, 0.6, 1.5])
    assert f[1] == pytest.approx(np.degrees(sub.lat_rad.iloc[1]), abs=1e-10)


def test_kfgins_week_rollover(tmp_path):
    sow = 604799.0 + np.arange(5) * 0.5              # 604799.0 ... 604801.0
    n = len(sow)
    z3 = np.zeros((n, 3))
    nav = kfgins.read_nav(kfgins.write_nav(tmp_path / "r.nav", 2300, sow, np.full(n, 0.8),
                                           np.full(n, 0.1), np.full(n, 100.0), z3, z3))
    assert nav.gps_week.tolist() == [2300, 2300, 2301, 2301, 2301]
    assert np.allclose(nav.sow_s, [604799.0, 604799.5, 0.0, 0.5, 1.0], atol=1e-9)
    p = kfgins.write_imu(tmp_path / "r_imu.txt", sow, z3, z3)
    raw = [float(line.split()[0]) for line in p.read_text().splitlines()]
    assert np.allclose(raw, [604799.0, 604799.5, 0.0, 0.5, 1.0], atol=1e-9)
    assert np.allclose(kfgins.read_imu(p).t_gps_sow_s, sow, atol=1e-9)
    assert np.allclose(kfgins.read_imu(p, unwrap=False).t_gps_sow_s, raw)
    week, s = kfgins.split_week(2300, [604800.0, -1.0, 2 * 604800.0 + 3.0])
    assert week.tolist() == [2301, 2299, 2302] and s.tolist() == [0.0, 604799.0, 3.0]


def test_kfgins_reader_accepts_commas_and_rejects_short_rows(tmp_path):
    p = tmp_path / "imu.txt"
    p.write_text("1.0,0.1,0.2,0.3,\t0.4,0.5,0.6\n2.0 0 0 0 0 0 0\n")
    imu = kfgins.read_imu(p)
    assert imu.dtheta_rad[0].tolist() == [0.1, 0.2, 0.3] and imu.dv_mps[0].tolist() == [0.4, 0.5, 0.6]
    p.write_text("1.0 0.1 0.2\n")
    with pytest.raises(InputError, match="imu.txt"):
        kfgins.read_imu(p)


# --- export ------------------------------------------------------------------------

def test_export_kfgins(run_dir, flight, tmp_path):
    df, meta = flight
    out = tmp_path / "out"
    paths = export_run(run_dir, "kfgins", out)
    assert [p.name for p in paths] == ["truth_imu.txt", "truth.nav"]
    imu = kfgins.read_imu(out / "truth_imu.txt")
    assert np.array_equal(imu.dtheta_rad, df[DTHETA_COLS].to_numpy())
    assert np.array_equal(imu.dv_mps, df[DV_COLS].to_numpy())
    assert np.allclose(imu.t_gps_sow_s, meta["gps_sow_s"] + df.t_s.to_numpy(), atol=1e-9, rtol=0)
    nav = kfgins.read_nav(out / "truth.nav")
    assert len(nav.sow_s) == len(df) and np.all(nav.gps_week == meta["gps_week"])


def test_export_kfgins_warns_on_week_crossing(tmp_path, flight):
    df, meta = flight
    meta = dict(meta, gps_sow_s=604796.0)
    write_truth(tmp_path / "run", df, meta)
    with pytest.warns(UserWarning, match="week boundary"):
        export_run(tmp_path / "run", "kfgins", tmp_path / "out")
    nav = kfgins.read_nav(tmp_path / "out" / "truth.nav")
    assert nav.gps_week[0] == 2300 and nav.gps_week[-1] == 2301


def test_export_csv(run_dir, flight, tmp_path):
    df, _ = flight
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (p,) = export_run(run_dir, "csv", tmp_path / "out")
    assert p.name == "truth.csv"
    back = pd.read_csv(p)
    assert list(back.columns) == TRUTH_COLS
    assert len(back) == len(df)
    for c in TRUTH_FLOAT_COLS:
        assert np.array_equal(back[c].to_numpy(), df[c].to_numpy()), c
    assert back["mode"].tolist() == df["mode"].tolist()


def test_export_unknown_format(run_dir, tmp_path):
    # (rinex is a format now: the satellite-level GNSS export)
    with pytest.raises(InputError, match="kfgins, csv, rinex"):
        export_run(run_dir, "nmea", tmp_path / "out")
    assert not (tmp_path / "out").exists()


# --- plot ---------------------------------------------------------------------------

def test_plot_flight_png(tmp_path, flight):
    import matplotlib.image as mpimg
    from testbed.plots import plot_flight
    df, meta = flight
    p = plot_flight(df, meta, tmp_path / "flight.png")
    assert p.stat().st_size > 10_000
    img = mpimg.imread(p)
    assert img.shape[:2] == (2000, 3200)          # laid out at 1600 x 1000 px, written at 200 dpi


def _overlaps(boxes) -> list:
    return [(i, j) for i in range(len(boxes)) for j in range(i + 1, len(boxes)) if boxes[i].overlaps(boxes[j])]


@pytest.mark.parametrize("which", ["maneuvering", "crowded"])
def test_flight_labels_do_not_overlap(flights, which):
    """flight.png's segment labels, measured on the drawn figure: no two label boxes overlap,
    none covers the track's legend, all inside the figure; on maneuvering (its first segments
    start close together) and on a synthetic flight of 40 segments of 15 s in a tight circle."""
    from testbed.plots import flight_figure, label_box
    if which == "maneuvering":
        df, meta = flights.get("maneuvering")
    else:
        df, meta = synthetic_truth(duration_s=600.0, rate_hz=20.0)
        df = df.copy()
        df["segment"] = (df["t_s"].to_numpy() // 15.0).astype(int)
        meta = {**meta, "segments": [{"index": k, "name": f"{k}:leg"} for k in range(40)]}
    fig = flight_figure(df, meta)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    ax = fig.axes[0]
    labels = [label_box(a, r) for a in ax.texts]        # each label's framed text
    assert len(labels) >= 5
    assert _overlaps(labels) == []
    leg = ax.get_legend().get_window_extent(r)
    assert not any(b.overlaps(leg) for b in labels)
    page = fig.bbox
    assert all(page.x0 <= b.x0 and b.x1 <= page.x1 and page.y0 <= b.y0 and b.y1 <= page.y1 for b in labels)


def test_plot_flight_vector_formats(tmp_path, flight):
    """The suffix chooses the format: a .pdf path gets PDF bytes, .svg an SVG document whose
    text stays text (vector: searchable labels); another suffix is refused and nothing is written."""
    from testbed.plots import plot_flight
    df, meta = flight
    pdf = plot_flight(df, meta, tmp_path / "flight.pdf")
    assert pdf.read_bytes()[:5] == b"%PDF-"
    svg = plot_flight(df, meta, tmp_path / "flight.SVG").read_text()
    assert "<svg" in svg[:2000] and "</svg>" in svg[-100:]
    with pytest.raises(InputError, match=r"flight\.jpg: figure format 'jpg' not supported \(allowed: \.png, \.pdf, \.svg\)"):
        plot_flight(df, meta, tmp_path / "flight.jpg")
    assert not (tmp_path / "flight.jpg").exists()


def test_plot_flight_decimates_long_flight(tmp_path):
    import matplotlib.image as mpimg
    from testbed.plots import MAX_POINTS, _decimate, plot_flight
    idx = _decimate(123_457)
    assert len(idx) <= MAX_POINTS and idx[0] == 0 and idx[-1] == 123_456
    df, meta = synthetic_truth(duration_s=600.0, rate_hz=200.0)     # 120k samples
    p = plot_flight(df, meta, tmp_path / "long.png")
    assert mpimg.imread(p).shape[:2] == (2000, 3200)


def test_atomic_output_permissions_follow_umask(tmp_path):
    """mkstemp's 0600 must not leak into the result: run outputs are shared files."""
    import os
    import stat

    from testbed.io.rundir import atomic_output
    old = os.umask(0o022)
    try:
        p = tmp_path / "x.txt"
        with atomic_output(p, "w") as f:
            f.write("hi")
        assert stat.S_IMODE(p.stat().st_mode) == 0o644
    finally:
        os.umask(old)
