"""Read queries of the studies for the API: a page of studies with their runs counted by
status, one study's counts, a study by name.

Beside `server.db.studies` (the study driver's writes) rather than in it: the dashboard's reads
need grouped counts, which the driver never does, and one query per page instead of one per study.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select

from server.db.models import Run, Study
from server.db.store import Store
from server.db.studies import study_dict


def _counts(s, study_ids: list[int]) -> dict[int, dict[str, int]]:
    out: dict[int, dict[str, int]] = {i: {} for i in study_ids}
    if not study_ids:
        return out
    q = (select(Run.study_id, Run.status, func.count(Run.id)).where(Run.study_id.in_(study_ids))
         .group_by(Run.study_id, Run.status))
    for sid, status, n in s.execute(q):
        out[sid][status] = int(n)
    return out


def _with_counts(st: Study, counts: dict[str, int]) -> dict[str, Any]:
    return {**study_dict(st, sum(counts.values())), "by_status": counts}


def _one(s, st: Study | None) -> dict[str, Any] | None:
    return None if st is None else _with_counts(st, _counts(s, [st.id])[st.id])


def page_studies(store: Store, limit: int, offset: int) -> tuple[list[dict[str, Any]], int]:
    """(studies newest first, from `offset`, at most `limit`; how many studies there are)."""
    with store.transaction() as s:
        total = s.scalar(select(func.count(Study.id))) or 0
        rows = list(s.scalars(select(Study).order_by(Study.id.desc()).limit(limit).offset(offset)))
        counts = _counts(s, [st.id for st in rows])
        return [_with_counts(st, counts[st.id]) for st in rows], int(total)


def get_study_counts(store: Store, study_id: int) -> dict[str, Any] | None:
    """The study with its runs counted by status (no runs read); None when there is none."""
    with store.transaction() as s:
        return _one(s, s.get(Study, study_id))


def study_by_name(store: Store, name: str) -> dict[str, Any] | None:
    with store.transaction() as s:
        return _one(s, s.scalar(select(Study).where(Study.name == name)))
