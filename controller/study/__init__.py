"""controller.study: parameter studies, knowing nothing of Ray or the database.

`spec` parses and checks a study spec (TOML), `points` expands it into points with stable keys
(`seeds`: refused where its seeds would vary nothing),
`run` drives one point as the server drives a run (in memory, for one transaction), `results`
makes the result table's rows. The Ray driver is `rollrace.study`; the tables, `server.db.studies`.
"""

from controller.study.points import Point, axis_value, expand
from controller.study.results import METRICS, parquet_name, result_row, result_rows, results_parquet
from controller.study.run import PointRun, drive_point
from controller.study.spec import Axis, StudyError, StudySpec, load_spec, parse_spec

__all__ = ["Axis", "METRICS", "Point", "PointRun", "StudyError", "StudySpec", "axis_value", "drive_point", "expand",
           "load_spec", "parquet_name", "parse_spec", "result_row", "result_rows", "results_parquet"]
