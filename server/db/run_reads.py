"""The runs as the dashboard reads and labels them: the run query, its filters, pages and
counts, and the runs' tags (checked here, stored in `run_tags`, migration 0005).

Functions of an open session; `server.db.store.Store` owns the sessions and keeps the API.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from typing import Any

from sqlalchemy import delete, func, insert, select
from sqlalchemy.orm import Session

from server.db.models import RUN_STATUSES, TAG_MAX_LEN, TAGS_MAX, Lap, Run, RunTag, Track
from server.db.rows import run_dict
from server.errors import InvalidInput, NotFound

TAG_CHARS = re.compile(r"[A-Za-z0-9_.:-]+")  # URL-safe as it is: ?tag=roll:on needs no escaping


def require_tag(tag: Any) -> str:
    if not isinstance(tag, str):
        raise InvalidInput(f"a tag must be a string, got {type(tag).__name__}")
    tag = tag.strip()
    if not tag:
        raise InvalidInput("a tag must not be empty")
    shown = tag if len(tag) <= 50 else tag[:47] + "..."
    if len(tag) > TAG_MAX_LEN:
        raise InvalidInput(f"tag '{shown}' is longer than {TAG_MAX_LEN} characters")
    if not TAG_CHARS.fullmatch(tag):
        raise InvalidInput(f"tag {shown!r} may only contain letters, digits and _ . : -")
    return tag


def require_tags(tags: Any) -> list[str]:
    """A run's tags: each checked, duplicates dropped, sorted (the order they read back in)."""
    if isinstance(tags, str) or not isinstance(tags, Iterable):
        raise InvalidInput(f"tags must be a list of strings, got {type(tags).__name__}")
    out = sorted({require_tag(t) for t in tags})
    if len(out) > TAGS_MAX:
        raise InvalidInput(f"a run has at most {TAGS_MAX} tags, got {len(out)}")
    return out


def run_query():
    # timed laps only: an out-lap is stored as lap 0 (its samples kept, outside every lap)
    laps_completed = (select(func.count(Lap.id)).where(Lap.run_id == Run.id, Lap.lap >= 1)
                      .correlate(Run).scalar_subquery())
    return select(Run, Track.name, laps_completed).join(Track, Track.id == Run.track_id)


def filtered(q, track_id: int | None = None, plant: str | None = None, roll: bool | None = None,
             status: str | None = None, tags: Sequence[str] | None = None):
    """`q` (a select over runs) narrowed to the runs matching every given filter; with tags,
    the runs that have all of them."""
    if track_id is not None:
        q = q.where(Run.track_id == track_id)
    if plant is not None:
        q = q.where(Run.plant == plant)
    if roll is not None:
        q = q.where(Run.roll == bool(roll))
    if status is not None:
        if status not in RUN_STATUSES:
            raise InvalidInput(f"unknown run status '{status}' (one of {', '.join(RUN_STATUSES)})")
        q = q.where(Run.status == status)
    wanted = sorted({require_tag(t) for t in tags or ()})
    if len(wanted) > TAGS_MAX:  # no run can match, and each tag is a clause the database must nest
        raise InvalidInput(f"filter by at most {TAGS_MAX} tags (a run has at most {TAGS_MAX}), got {len(wanted)}")
    for tag in wanted:
        q = q.where(Run.id.in_(select(RunTag.run_id).where(RunTag.tag == tag)))
    return q


def tags_by_run(s: Session, run_ids: Sequence[int]) -> dict[int, list[str]]:
    if not run_ids:
        return {}
    out: dict[int, list[str]] = {}
    q = select(RunTag.run_id, RunTag.tag).where(RunTag.run_id.in_(list(run_ids))).order_by(RunTag.run_id, RunTag.tag)
    for run_id, tag in s.execute(q):
        out.setdefault(run_id, []).append(tag)
    return out


def run_dicts(s: Session, rows: Sequence) -> list[dict[str, Any]]:
    """Rows of run_query() as the store's run dicts, each with its tags (one more query)."""
    tags = tags_by_run(s, [row[0].id for row in rows])
    return [{**run_dict(*row), "tags": tags.get(row[0].id, [])} for row in rows]


def run_in(s: Session, run_id: int, fresh: bool = False) -> dict[str, Any] | None:
    q = run_query().where(Run.id == run_id)
    if fresh:  # after a write in this session: the row as written, not the identity map's
        q = q.execution_options(populate_existing=True)
    row = s.execute(q).first()
    return None if row is None else run_dicts(s, [row])[0]


def list_runs(s: Session, limit: int | None = None, offset: int = 0, **filters) -> list[dict[str, Any]]:
    q = filtered(run_query(), **filters).order_by(Run.created_at.desc(), Run.id.desc())
    if offset:
        q = q.offset(max(0, int(offset)))
    if limit is not None:
        q = q.limit(max(0, int(limit)))
    return run_dicts(s, s.execute(q).all())


def count_runs(s: Session, **filters) -> int:
    return int(s.scalar(filtered(select(func.count(Run.id)), **filters)))


def set_tags(s: Session, run_id: int, tags: Sequence[str]) -> None:
    """Replace the run's tags (already checked with require_tags)."""
    if s.scalar(select(Run.id).where(Run.id == run_id).with_for_update()) is None:
        raise NotFound(f"no run {run_id}")
    s.execute(delete(RunTag).where(RunTag.run_id == run_id))
    if tags:
        s.execute(insert(RunTag), [{"run_id": run_id, "tag": t} for t in tags])
