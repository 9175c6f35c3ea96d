"""The campaign result store: a Parquet dataset that pandas and DuckDB read as it is.

Layout of a campaign directory ``DIR``::

    DIR/manifest.json            the campaign (testbed.campaign.spec.Campaign.manifest, plus its
                                 ``campaign_id``)
    DIR/results/<run_id>.parquet one file per finished run: its score rows
                                 (status "ok") or one row with its error (status "failed")
    DIR/quarantine/              files a resume found in results/ and set aside (see below)

Every file is written to a temporary name and renamed (:func:`testbed.io.rundir.atomic_output`),
so a reader or a killed process sees a run either whole or not at all; a run that was in flight
when the process died left only a temporary file, which is removed and redone.

A result file describes itself, so no second file has to be kept consistent with it (a crash
between two writes cannot leave a result and a record of it that disagree): its Parquet
key-value metadata holds ``testbed.run_id``, ``testbed.campaign_id`` (:func:`campaign_id`, a
hash of the campaign's run ids) and ``testbed.rows`` (its row count), and its pages carry CRC
checksums.  A file is trusted (:func:`read_result`) only if its name is a run of the campaign,
its tags name that run and campaign, and it reads back whole: every page passes its checksum and
the row count is the recorded one.  On resume (:func:`resume`) a file that does not read back
is *corrupt*: reported, moved to ``DIR/quarantine/`` and its run redone; a file that is not one
of the campaign's results (another name, another campaign's tag) is *foreign*: reported, moved
to ``DIR/quarantine/`` and not counted.  Nothing is deleted.  Readers (:func:`read_results`,
``testbed summarize``) skip such files and report them, and leave them where they are.
Files written before results carried tags are trusted when they read back whole and hold only
their own run's rows.

Rows of an "ok" run: one per (mode, platform), ``mode`` a truth label or ``"all"`` (the whole
run), with columns ``run_id``, the run's parameters (:data:`PARAM_COLS`), ``status``,
``error`` (null), ``mode``, ``platform``, every :data:`testbed.scoring.SCORE_KEYS` metric,
``mode_accuracy`` (the master's, per run), ``nees`` (the platform's mean NEES, where it has a
covariance), ``drift_h_{10,30,60,120}_m`` (the first outage's horizontal drift) and
``wall_s`` (the run's wall time).  A failed run has one row with ``status="failed"`` and the
error text, metrics null.  ``pd.read_parquet(DIR / "results")`` reads them all.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Callable, NamedTuple

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from testbed.errors import InputError
from testbed.io.rundir import atomic_output

PARAM_COLS = ("mission", "aircraft", "imu", "calibration", "gnss", "schedule", "outages", "draw",
              "seed", "flight_seed")
DRIFT_AFTER = ("10", "30", "60", "120")
#: per platform, on the "all" rows (testbed.scoring.faults): seconds in the master while off
#: by more than 3 sigma, the longest such stretch after an injected fault's onset (NaN: no
#: fault), and the share of the run convicted while inside 3 sigma
FAULT_COLS = ("exposed_s", "fault_longest_exposure_s", "healthy_convicted_share")
RESULTS = "results"
MANIFEST = "manifest.json"
QUARANTINE = "quarantine"
TAG_RUN, TAG_CAMPAIGN, TAG_ROWS = "testbed.run_id", "testbed.campaign_id", "testbed.rows"


def _metric_cols():
    from testbed.scoring import SCORE_KEYS
    return (list(SCORE_KEYS) + ["mode_accuracy", "nees"] + [f"drift_h_{a}_m" for a in DRIFT_AFTER]
            + list(FAULT_COLS))


def columns() -> list[str]:
    """The dataset's columns, in order."""
    return (["run_id", *PARAM_COLS, "status", "error", "mode", "platform"] + _metric_cols()
            + ["wall_s"])


def _param_values(params: dict) -> dict:
    d = {k: params.get(k) for k in PARAM_COLS}
    d["calibration"] = params.get("calibration") or "none"
    d["outages"] = json.dumps(params.get("outages", []))
    return d


def score_rows(run_id: str, params: dict, score: dict, wall_s: float) -> pd.DataFrame:
    """The rows of a finished run (see the module)."""
    base = {"run_id": run_id, **_param_values(params), "status": "ok", "error": None}
    md = score.get("mode_detection") or {}
    acc = md.get("accuracy")
    drift = (score.get("outages") or [{}])[0].get("drift_h_m", {}) if score.get("outages") else {}
    rows = []
    blocks = [(m, v) for m, v in score["modes"].items()] + [("all", score["overall"])]
    for mode, per_platform in blocks:
        for p, entry in per_platform.items():
            r = dict(base, mode=mode, platform=p, **entry, mode_accuracy=acc,
                     nees=(score.get("nees") or {}).get(p), wall_s=float(wall_s))
            for a in DRIFT_AFTER:
                r[f"drift_h_{a}_m"] = (drift.get(p) or {}).get(a)
            if mode == "all":
                r.update(_fault_values(score.get("fault_detection"), p))
            rows.append(r)
    return _frame(rows)


def _fault_values(fd: dict | None, platform: str) -> dict:
    """The :data:`FAULT_COLS` of one platform from ``score["fault_detection"]``."""
    if not fd or platform not in fd.get("platforms", {}):
        return {}
    d = fd["platforms"][platform]
    longest = [f["platforms"][platform]["longest_exposure_s"] for f in fd.get("faults", [])
               if platform in f.get("platforms", {})]
    return {"exposed_s": d["exposed_s"], "healthy_convicted_share": d["healthy_convicted_share"],
            "fault_longest_exposure_s": max(longest) if longest else None}


def failure_row(run_id: str, params: dict, error: str, wall_s: float) -> pd.DataFrame:
    """The one row of a failed run."""
    return _frame([{"run_id": run_id, **_param_values(params), "status": "failed",
                    "error": str(error), "mode": None, "platform": None, "wall_s": float(wall_s)}])


def _frame(rows) -> pd.DataFrame:
    df = pd.DataFrame(rows).reindex(columns=columns())
    for c in _metric_cols() + ["wall_s"]:
        df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
    for c in ("draw", "seed", "flight_seed"):
        df[c] = df[c].astype("int64")
    for c in ("run_id", "mission", "aircraft", "imu", "calibration", "gnss", "schedule", "outages", "status",
              "error", "mode", "platform"):
        df[c] = df[c].astype("string")
    return df


def campaign_id(manifest: dict) -> str:
    """The campaign's id (16 hex digits): its manifest's ``campaign_id``, else the hash of its
    run ids (what makes two campaigns the same one for a resume, :func:`open_store`)."""
    if manifest.get("campaign_id"):
        return str(manifest["campaign_id"])
    text = json.dumps(list(manifest.get("run_ids") or []), separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def write_result(out_dir, run_id: str, df: pd.DataFrame, campaign: str | None = None) -> Path:
    """Write one run's rows atomically as ``results/<run_id>.parquet``, tagged with the run id,
    the campaign id ``campaign`` (None: the one of ``out_dir``'s manifest, if it has one) and
    the row count, with page checksums (see the module)."""
    out = Path(out_dir)
    if campaign is None and (out / MANIFEST).is_file():
        campaign = campaign_id(read_manifest(out))
    table = pa.Table.from_pandas(df, preserve_index=False)
    tags = {TAG_RUN: run_id, TAG_ROWS: str(len(df))}
    if campaign:
        tags[TAG_CAMPAIGN] = campaign
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           **{k.encode(): v.encode() for k, v in tags.items()}})
    p = out / RESULTS / f"{run_id}.parquet"
    with atomic_output(p, "wb") as f:
        pq.write_table(table, f, write_page_checksum=True)
    return p


class Rejected(NamedTuple):
    """A file in ``results/`` that is not a trusted result: ``kind`` "corrupt" (it does not
    read back whole: its run is redone) or "foreign" (not one of this campaign's results)."""
    path: Path
    kind: str
    why: str


def read_result(path, campaign: str | None, planned=None) -> tuple[pd.DataFrame | None, Rejected | None]:
    """The rows of result file ``path`` if it is trusted, else (None, why it is not).

    campaign : the campaign id the file must carry (None: not checked); planned : the run ids
    of the campaign (None: not checked).  See the module for the rule."""
    path = Path(path)
    run_id = path.stem
    if planned is not None and run_id not in planned:
        return None, Rejected(path, "foreign", "its name is not a run of this campaign")
    try:
        meta = pq.ParquetFile(path).schema_arrow.metadata or {}
    except Exception as e:            # any failure to parse the footer: a truncated or mangled file
        return None, Rejected(path, "corrupt", f"does not read back: {_first_line(e)}")
    tags = {k.decode(errors="replace"): v.decode(errors="replace") for k, v in meta.items()
            if k.startswith(b"testbed.")}
    if campaign and tags.get(TAG_CAMPAIGN, campaign) != campaign:
        return None, Rejected(path, "foreign", f"written by another campaign (id {tags[TAG_CAMPAIGN]}, "
                                               f"this one is {campaign})")
    if tags.get(TAG_RUN, run_id) != run_id:
        return None, Rejected(path, "foreign", f"holds the rows of run {tags[TAG_RUN]}")
    try:
        df = pd.read_parquet(path, page_checksum_verification=True)
    except Exception as e:            # a page that fails its checksum or does not decode
        return None, Rejected(path, "corrupt", f"does not read back: {_first_line(e)}")
    if TAG_ROWS in tags and tags[TAG_ROWS] != str(len(df)):
        return None, Rejected(path, "corrupt", f"{len(df)} rows, {tags[TAG_ROWS]} written")
    missing = [c for c in ("run_id", "status") if c not in df.columns]
    if missing:
        return None, Rejected(path, "foreign", f"not a campaign result (no column {', '.join(missing)})")
    if not len(df) or (df["run_id"] != run_id).any():
        return None, Rejected(path, "foreign", "its rows are not all of run " + run_id)
    return df, None


def _first_line(e: BaseException) -> str:
    text = str(e).strip() or type(e).__name__
    return text.splitlines()[0]


def read_manifest(out_dir) -> dict:
    """``out_dir``'s manifest; :class:`InputError` when it cannot be read."""
    mp = Path(out_dir) / MANIFEST
    try:
        m = json.loads(mp.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as e:     # unreadable, not UTF-8, not JSON
        raise InputError(f"{mp}: unreadable campaign manifest ({e}) (allowed: the manifest "
                         f"testbed campaign wrote)") from None
    if not isinstance(m, dict):
        raise InputError(f"{mp}: expected a JSON object, got {type(m).__name__} (allowed: the "
                         f"manifest testbed campaign wrote)")
    return m


def _scan(out_dir, manifest: dict | None, clean: bool) -> tuple[dict[str, pd.DataFrame], list[Rejected]]:
    """(trusted rows by run id, in file order; rejected files) of ``out_dir/results``.  With
    ``clean`` (a campaign about to run, never a reader: a running campaign may be writing one),
    leftover temporary files of runs in flight when a process died are removed (those runs are
    redone)."""
    d = Path(out_dir) / RESULTS
    if not d.is_dir():
        return {}, []
    if clean:
        for tmp in d.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
    if manifest is None and (Path(out_dir) / MANIFEST).is_file():
        manifest = read_manifest(out_dir)
    cid = campaign_id(manifest) if manifest else None
    planned = set(manifest.get("run_ids") or []) if manifest else None
    good, bad = {}, []
    for p in sorted(d.glob("*.parquet")):
        df, why = read_result(p, cid, planned)
        if why is None:
            good[p.stem] = df
        else:
            bad.append(why)
    return good, bad


def _warn(line: str) -> None:
    print(f"warning: {line}", file=sys.stderr)


def finished_ids(out_dir, manifest: dict | None = None) -> set[str]:
    """Run ids with a trusted result file (ok or failed) in ``out_dir`` (``manifest``: the
    campaign's, None: ``out_dir``'s own if it has one); leftover temporary files are removed."""
    return set(_scan(out_dir, manifest, clean=True)[0])


def resume(out_dir, manifest: dict, report: Callable[[str], None] | None = None) -> tuple[set[str], list[Rejected]]:
    """Check ``out_dir/results`` before resuming the campaign of ``manifest``: returns (the run
    ids with a trusted result, the rejected files).  Each rejected file is moved to
    ``out_dir/quarantine/`` and reported (one line naming it and why) through ``report`` (None:
    a warning on stderr): a corrupt result's run is then redone, a foreign file is not counted."""
    report = report or _warn
    good, bad = _scan(out_dir, manifest, clean=True)
    for r in bad:
        dest = _set_aside(Path(out_dir), r.path)
        if r.kind == "corrupt":
            report(f"{r.path}: corrupt ({r.why}): moved to {dest}; the run is redone")
        else:
            report(f"{r.path}: not a result of this campaign ({r.why}): moved to {dest}, not counted")
    return set(good), bad


def _set_aside(out: Path, p: Path) -> Path:
    q = out / QUARANTINE
    q.mkdir(exist_ok=True)
    dest, n = q / p.name, 0
    while dest.exists():
        n += 1
        dest = q / f"{p.stem}.{n}{p.suffix}"
    p.replace(dest)
    return dest


def open_store(out_dir, manifest: dict) -> str:
    """Create ``out_dir`` with its manifest, or check that it holds the same campaign (the
    same run ids) before resuming; a different campaign in it is refused (exit 2).  Returns the
    campaign id (:func:`campaign_id`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mp = out / MANIFEST
    cid = campaign_id(manifest)
    if mp.exists():
        old = read_manifest(out)
        if old.get("run_ids") != manifest["run_ids"]:
            raise InputError(f"{out}: holds a different campaign ({old.get('name')!r}, "
                             f"{old.get('n_runs')} runs); use another --out directory")
        return cid
    with atomic_output(mp, "w") as f:
        json.dump({**manifest, "campaign_id": cid}, f, indent=1)
    return cid


def read_results(out_dir, report: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Every trusted stored row (an empty frame with the columns when none); files that are not
    trusted results of the campaign (see the module) are skipped, each reported through
    ``report`` in one line (None: a warning on stderr), and left where they are."""
    report = report or _warn
    good, bad = _scan(out_dir, None, clean=False)
    for r in bad:
        what = "corrupt" if r.kind == "corrupt" else "not a result of this campaign"
        report(f"{r.path}: {what} ({r.why}): skipped")
    if not good:
        return pd.DataFrame(columns=columns())
    df = pd.concat(list(good.values()), ignore_index=True)
    # stores written before campaigns had a calibration axis: their runs were uncalibrated
    if "calibration" not in df.columns:
        df.insert(df.columns.get_loc("imu") + 1, "calibration", pd.Series("none", index=df.index, dtype="string"))
    # and before the fault scores: none recorded
    for c in FAULT_COLS:
        if c not in df.columns:
            df.insert(df.columns.get_loc("wall_s"), c, pd.Series(float("nan"), index=df.index, dtype="float64"))
    return df


__all__ = ["PARAM_COLS", "Rejected", "campaign_id", "columns", "failure_row", "finished_ids",
           "open_store", "read_manifest", "read_result", "read_results", "resume", "score_rows",
           "write_result"]
