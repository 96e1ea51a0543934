"""Telemetry and lap tables of one run: CSV and Parquet bytes (pure: a run document in, bytes out)."""

from __future__ import annotations

import csv
import io
import json
import math
from typing import Any, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from controller.laps import lap_table
from controller.telemetry import UNITS
from server.reports import _doc

# A unit as a column-name suffix, the way TUMFTM's raceline CSVs (and ours) write them: x_m, vx_mps.
UNIT_SUFFIX = {"s": "s", "m": "m", "rad": "rad", "rad/s": "radps", "m/s": "mps", "m/s^2": "mps2", "N m": "Nm",
               "N": "N", "ms": "ms"}
LAP_UNITS = {"t_start": "s", "t_end": "s"}  # the lap table's other columns carry their unit already


def _sample_table(doc: Mapping[str, Any]) -> tuple[list[str], dict[str, np.ndarray], np.ndarray]:
    cols = _doc.samples(doc)
    lap = _doc.lap_column(doc, cols)
    names = [c for c in cols if c != "lap"]
    return names, cols, lap


def _cell(x: float) -> str:
    # repr of a float is its shortest exact form, so the CSV round-trips bit for bit; NaN: empty.
    return repr(float(x)) if math.isfinite(x) else ""


def csv_header(names, units: Mapping[str, str] = UNITS) -> list[str]:
    """Column names with their unit as a suffix (psi -> psi_rad, v -> v_mps): a CSV has no other
    place for units, and the stored radians must not pass for the degrees the pages show. A name
    that already ends in its unit (solve_ms, progress_m), a dimensionless one (ltr, lap) and one
    without a known unit stay as they are."""
    out = []
    for name in names:
        suffix = UNIT_SUFFIX.get(units.get(name, ""), "")
        out.append(name if not suffix or name.endswith("_" + suffix) else f"{name}_{suffix}")
    return out


def samples_csv(doc: Mapping[str, Any]) -> bytes:
    """One row per telemetry sample: the sample columns in document order, then `lap` (0: outside a
    lap); the header names each column's unit (csv_header)."""
    names, cols, lap = _sample_table(doc)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(csv_header(names + ["lap"]))
    arrays = [cols[c].tolist() for c in names]
    for i, k in enumerate(lap.tolist()):
        w.writerow([_cell(a[i]) for a in arrays] + [k])
    return buf.getvalue().encode("utf-8")


def _schema_metadata(doc: Mapping[str, Any]) -> dict[bytes, bytes]:
    m = _doc.meta(doc)
    slim = {k: v for k, v in m.items() if k != "params"}
    return {
        b"rollrace.run_id": (_doc.run_id(doc) or "").encode(),
        b"rollrace.label": _doc.label(doc).encode(),
        b"rollrace.meta": json.dumps(slim, default=str).encode(),
        b"rollrace.params": json.dumps(m.get("params") or {}, default=str).encode(),
        b"rollrace.laps": json.dumps(doc.get("laps") or [], default=str).encode(),
    }


def samples_parquet(doc: Mapping[str, Any]) -> bytes:
    """The same columns as samples_csv, by their plain names (each field's metadata "unit" holds
    its unit): float64 telemetry (NaN stored as null) and an int64 `lap`.

    Schema metadata: rollrace.run_id, rollrace.label, rollrace.meta (JSON, params left out),
    rollrace.params and rollrace.laps (JSON).
    """
    names, cols, lap = _sample_table(doc)
    arrays = [pa.array(cols[c], type=pa.float64(), from_pandas=True) for c in names]
    arrays.append(pa.array(lap, type=pa.int64()))
    fields = [pa.field(c, pa.float64(), metadata={b"unit": UNITS[c].encode()} if c in UNITS else None)
              for c in names] + [pa.field("lap", pa.int64())]
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=_schema_metadata(doc)))
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    return buf.getvalue()


LAP_COLUMNS = (
    "lap", "time_s", "t_start", "t_end", "mean_speed_mps", "peak_speed_mps", "mean_lateral_accel_mps2",
    "peak_lateral_accel_mps2", "mean_abs_cte_m", "peak_abs_cte_m", "mean_abs_ltr", "peak_abs_ltr",
)


def lap_rows(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per completed lap: lap time, start/end and the paper's metrics over the lap's samples."""
    cols = _doc.samples(doc)
    lps = _doc.laps(doc, cols["t"])
    if not lps:
        return []
    metrics = lap_table(cols, lps)
    return [{"lap": lp.lap, "time_s": lp.time_s, "t_start": lp.t_start, "t_end": lp.t_end} | row
            for lp, row in zip(lps, metrics)]


def laps_csv(doc: Mapping[str, Any]) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(csv_header(LAP_COLUMNS, LAP_UNITS))
    for row in lap_rows(doc):
        w.writerow([row["lap"]] + [_cell(row[c]) if row[c] is not None else "" for c in LAP_COLUMNS[1:]])
    return buf.getvalue().encode("utf-8")
