"""Run logging: TensorBoard scalars and a crash-safe ``metrics.csv`` of evaluation rows.

``metrics.csv`` is appended one fsynced row at a time; on start a partial last line (from a crash
mid-write) is dropped, and on resume from step ``S`` every row with ``step > S`` is dropped (atomic
rewrite), so a resumed run never has duplicate or future rows. Log and evaluate step ``S`` before
saving the checkpoint for ``S``: rows and scalars at ``S`` are kept on resume.
"""

from __future__ import annotations

import csv
import io
import math
import numbers
import os
from pathlib import Path
from typing import Any

from kgm3po.train.run_dir import atomic_write_bytes, fsync_dir

METRICS_NAME = "metrics.csv"
TENSORBOARD_DIR = "tensorboard"
CSV_COLUMNS = ("step", "return", "success", "normalized_score", "seed")
_INT_COLUMNS = {"step", "seed"}


def _format(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if hasattr(value, "item"):  # 0-d tensors
        return _format(value.item())
    return str(value)


def _parse(column: str, text: str) -> Any:
    if text == "":
        return None
    try:
        if column in _INT_COLUMNS:
            f = float(text)
            return int(f) if f.is_integer() else f
        return float(text)
    except ValueError:
        return text


def _complete_lines(text: str) -> str:
    """``text`` without a trailing partial line (one not ended by a newline)."""
    return text if not text or text.endswith("\n") else text[: text.rfind("\n") + 1]


def _read_rows(path: Path) -> tuple[list[str] | None, list[dict[str, str]]]:
    text = _complete_lines(path.read_text(encoding="utf-8"))
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        return None, []
    if tuple(header[: len(CSV_COLUMNS)]) != CSV_COLUMNS:
        raise ValueError(
            f"{path}: unexpected header {','.join(header)!r}, expected it to start with "
            f"{','.join(CSV_COLUMNS)!r}; move the file away or use another run directory"
        )
    rows = [dict(zip(header, r, strict=False)) for r in reader if r]
    return header, rows


def read_metrics(run_dir: Path) -> list[dict[str, Any]]:
    """Rows of ``run_dir/metrics.csv`` as dicts (step/seed int, other columns float, blank None); [] if absent."""
    path = Path(run_dir) / METRICS_NAME
    if not path.is_file():
        return []
    _, rows = _read_rows(path)
    return [{k: _parse(k, v) for k, v in row.items()} for row in rows]


def _encode_rows(header: list[str], rows: list[dict[str, str]]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows([[row.get(c, "") for c in header] for row in rows])
    return buf.getvalue().encode("utf-8")


def _row_step(row: dict[str, str]) -> float:
    try:
        return float(row.get("step", ""))
    except ValueError:
        return math.inf  # unparsable rows are treated as corrupt and dropped on resume


class RunLogger:
    """TensorBoard scalars under ``run_dir/tensorboard`` and evaluation rows in ``run_dir/metrics.csv``.

    ``resume_step=S`` drops CSV rows with ``step > S`` and opens TensorBoard with ``purge_step=S + 1``, which
    hides events logged after ``S`` by the interrupted run. ``tensorboard=False`` makes ``scalars`` a no-op.
    """

    def __init__(self, run_dir: Path, resume_step: int | None = None, tensorboard: bool = True, flush_secs: int = 10):
        self.run_dir = Path(run_dir)
        self.metrics_path = self.run_dir / METRICS_NAME
        self.tensorboard_dir = self.run_dir / TENSORBOARD_DIR
        self.resume_step = resume_step
        self.tensorboard = tensorboard
        self.flush_secs = flush_secs
        self._writer: Any = None
        self._columns: list[str] | None = None
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.metrics_path.is_file():
            self._repair_metrics()

    def _repair_metrics(self) -> None:
        raw = self.metrics_path.read_text(encoding="utf-8")
        header, rows = _read_rows(self.metrics_path)
        kept = rows if self.resume_step is None else [r for r in rows if _row_step(r) <= self.resume_step]
        if header is None:
            if raw:
                atomic_write_bytes(self.metrics_path, b"")
            return
        self._columns = header
        if len(kept) != len(rows) or raw != _complete_lines(raw):
            atomic_write_bytes(self.metrics_path, _encode_rows(header, kept))

    def scalars(self, step: int, values: dict[str, float], prefix: str = "train") -> None:
        """Log ``values`` as TensorBoard scalars tagged ``<prefix>/<name>`` at ``step``."""
        if not self.tensorboard or not values:
            return
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if self.resume_step is None else self.resume_step + 1
            self._writer = SummaryWriter(
                log_dir=str(self.tensorboard_dir), purge_step=purge, flush_secs=self.flush_secs
            )
        for name, value in values.items():
            tag = f"{prefix}/{name}" if prefix else name
            self._writer.add_scalar(tag, float(value), global_step=int(step))

    def eval_row(
        self, step: int, mean_return: float, success: float, normalized_score: float, seed: int, **extra: Any
    ) -> None:
        """Append one evaluation row to ``metrics.csv`` (flushed and fsynced).

        Extra columns are fixed by the first row written to the file; later rows may leave them blank but
        may not add new ones.
        """
        row = {
            "step": step,
            "return": mean_return,
            "success": success,
            "normalized_score": normalized_score,
            "seed": seed,
            **extra,
        }
        new_file = self._columns is None
        if new_file:
            self._columns = [*CSV_COLUMNS, *extra]
        else:
            unknown = [k for k in extra if k not in self._columns]
            if unknown:
                raise ValueError(
                    f"{self.metrics_path}: unknown column(s) {unknown}; columns are fixed at the "
                    f"first row ({','.join(self._columns)})"
                )
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        if new_file:
            writer.writerow(self._columns)
        writer.writerow([_format(row.get(c)) for c in self._columns])
        with open(self.metrics_path, "a", encoding="utf-8", newline="") as f:
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())
        if new_file:
            fsync_dir(self.run_dir)

    def flush(self) -> None:
        """Flush pending TensorBoard events to disk."""
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        """Flush and close the TensorBoard writer (the CSV is always on disk already)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
