"""The records file of an evaluation: its settings, then one record per finished episode.

``evaluate.py`` appends each episode's record to this JSON-lines file the moment the episode
finishes (:class:`agents.files.LineLog`: each line flushed and synced), so a run that is
interrupted or killed keeps every finished episode, and ``evaluate.py --resume`` continues
it: :func:`resume_log` checks that the file was written with the same settings and gives
back its records, whose tasks the run then skips.

Format: line 1 is ``{"format": FORMAT, "settings": {...}}`` (what decides the records:
agents, env ids, seeds, env config, ...); every further line is one
:meth:`~agents.evaluation.records.EpisodeRecord.to_dict`, in the order the episodes
finished.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from agents.evaluation.records import EpisodeRecord, to_jsonable
from agents.files import LineLog

__all__ = ["FORMAT", "append_record", "records_path", "resume_log", "start_log", "task_key"]

FORMAT = "autopark-eval-records-v1"
"""``format`` of the header line of a records file."""


def records_path(json_path: str | os.PathLike) -> Path:
    """The records file beside a results file: ``results.json`` -> ``results.jsonl``."""
    path = Path(json_path)
    return path.with_suffix(".jsonl") if path.suffix == ".json" else Path(f"{path}.jsonl")


def task_key(item: Any) -> tuple[str, str, int]:
    """``(agent label, env id, seed)`` of an :class:`~agents.evaluation.runner.EpisodeTask`
    or an :class:`EpisodeRecord`: one episode of an evaluation."""
    label = getattr(item, "label", None) or getattr(item, "agent_name", None) or item.agent
    return (str(label), str(item.env_id), int(item.seed))


def start_log(path: str | os.PathLike, settings: dict[str, Any]) -> LineLog:
    """A new records file at ``path`` (replacing one there) holding the header of ``settings``."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return LineLog(path, [_header(settings)])


def append_record(log: LineLog, record: EpisodeRecord, include_series: bool = True) -> None:
    """Add ``record`` as one line (its time series too with ``include_series``)."""
    log.append(json.dumps(record.to_dict(include_series=include_series), allow_nan=False))


def resume_log(
    path: str | os.PathLike, settings: dict[str, Any]
) -> tuple[dict[tuple[str, str, int], EpisodeRecord], LineLog]:
    """The finished records of the records file at ``path``, by :func:`task_key`, and the
    file opened to go on.

    ``ValueError`` if the file is not a records file or its settings differ from
    ``settings`` (naming what differs). Records of episodes that ended in an exception
    are dropped, so that the run tries them again; a torn last line (a writer killed
    mid-line) is dropped too. The file is rewritten, atomically, with what is kept.
    """
    path = Path(path)
    lines = LineLog.read(path)
    saved = _read_header(path, lines[0] if lines else "")
    differ = _differences(saved, _normalised(settings))
    if differ:
        raise ValueError(
            f"cannot resume {path}: it was written with other settings ({'; '.join(differ)})"
        )
    records: dict[tuple[str, str, int], EpisodeRecord] = {}
    kept = [lines[0]]
    for n, line in enumerate(lines[1:], start=2):
        try:
            record = EpisodeRecord.from_dict(json.loads(line))
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{path}, line {n}: not an episode record ({exc})") from None
        if record.error is None:
            records[task_key(record)] = record
            kept.append(line)
    return records, LineLog(path, kept)


def _header(settings: dict[str, Any]) -> str:
    return json.dumps({"format": FORMAT, "settings": _normalised(settings)}, allow_nan=False)


def _normalised(settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` as they read back from JSON (tuples become lists, NaN None)."""
    return json.loads(json.dumps(to_jsonable(settings), allow_nan=False))


def _read_header(path: Path, line: str) -> dict[str, Any]:
    try:
        header = json.loads(line)
    except ValueError:
        header = None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"{path} is not an evaluate.py records file (format {FORMAT!r})")
    return header["settings"]


def _differences(saved: dict[str, Any], now: dict[str, Any]) -> list[str]:
    return [
        f"{key}: {_short(saved.get(key))} in the file, {_short(now.get(key))} now"
        for key in sorted(set(saved) | set(now))
        if saved.get(key) != now.get(key)
    ]


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
