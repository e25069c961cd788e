"""Progress lines for long phases, and solve summaries as text tables.

Long phases (neighbour search, PD assembly, factorisation, iterative solves) report
through Python :mod:`logging` on the ``dolfinx_pdcuf.progress`` logger at level INFO:
a line every ``interval`` seconds with the count, the rate and the estimated time left,
but only once the phase has run for ``delay`` seconds (about 2 s), so quick phases stay
silent. The package adds no handler and sets no level: with Python's defaults (root
level WARNING) nothing is printed; :func:`enable_logging` turns the lines on.

Usage::

    with Progress("PD assembly", total=n_blocks, unit="blocks") as p:
        for chunk in chunks:
            ...
            p.update(len(chunk))

    for k in Progress("neighbour search", total=n).track(range(n)):
        ...

    ksp.setMonitor(Progress("PD solve", unit="its").ksp_monitor(rtol=1e-8))

Summaries: :class:`SolveSummary` holds what a solve reports (dofs per block, time per
phase, memory, residuals) as a dict and prints it as an aligned table;
:func:`format_table` prints a list of records (one row each, e.g. the rows of
:mod:`dolfinx_pdcuf.studies.rows`) the same way.
"""

from __future__ import annotations

import logging
import math
import resource
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

__all__ = [
    "Progress",
    "SolveSummary",
    "enable_logging",
    "format_table",
    "format_value",
    "logger",
    "peak_memory_mb",
]

#: The logger of the progress lines (child of the package logger "dolfinx_pdcuf").
logger = logging.getLogger("dolfinx_pdcuf.progress")
logging.getLogger("dolfinx_pdcuf").addHandler(logging.NullHandler())

T = TypeVar("T")


def enable_logging(level: int = logging.INFO, stream=None) -> logging.Logger:
    """Show the package's log lines (progress at INFO) on ``stream`` (default stderr).

    Adds one StreamHandler to the ``dolfinx_pdcuf`` logger (only once) and sets its level.

    Returns:
        The package logger.
    """
    pkg = logging.getLogger("dolfinx_pdcuf")
    pkg.setLevel(level)
    if not any(getattr(h, "_pdcuf", False) for h in pkg.handlers):
        h = logging.StreamHandler(stream or sys.stderr)
        h.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s", "%H:%M:%S"))
        h._pdcuf = True  # type: ignore[attr-defined]
        pkg.addHandler(h)
    return pkg


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    if s < 60:
        return f"{s:.1f} s"
    m, s = divmod(int(round(s)), 60)
    if m < 60:
        return f"{m} min {s:02d} s"
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min"


class Progress:
    """Periodic progress lines of one phase: count, rate, ETA; silent for quick phases.

    Args:
        phase: name printed at the start of every line.
        total: number of items, if known (enables percentage and ETA).
        unit: what is counted ("particles", "its", ...).
        delay: seconds before the first line (quick phases print nothing at all).
        interval: seconds between lines.
        log: the logger (default :data:`logger`); lines go out at ``level``.
        level: logging level of the lines.
        clock: time source in seconds (injectable for tests).

    Attributes:
        done: items done so far.
        lines: number of lines emitted.
    """

    def __init__(
        self,
        phase: str,
        total: int | None = None,
        unit: str = "items",
        delay: float = 2.0,
        interval: float = 2.0,
        log: logging.Logger | None = None,
        level: int = logging.INFO,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        if total is not None and (int(total) != total or total < 0):
            raise ValueError(f"Progress: total = {total!r}, expected a non-negative integer or None.")
        if delay < 0 or interval <= 0:
            raise ValueError(f"Progress: delay = {delay}, interval = {interval}: need delay >= 0, interval > 0.")
        self.phase = phase
        self.total = None if total is None else int(total)
        self.unit = unit
        self.delay = float(delay)
        self.interval = float(interval)
        self.log = log or logger
        self.level = level
        self.clock = clock
        self.done = 0
        self.lines = 0
        self.start = clock()
        self._last = -math.inf
        self._closed = False

    # ------------------------------------------------------------------ counting
    @property
    def elapsed(self) -> float:
        """Seconds since the start."""
        return self.clock() - self.start

    def update(self, n: int = 1) -> None:
        """Count ``n`` more items done (and maybe print a line)."""
        self.set(self.done + n)

    def set(self, done: int, extra: str = "") -> None:
        """Set the count of items done (and maybe print a line, with ``extra`` appended)."""
        self.done = done
        now = self.clock()
        t = now - self.start
        if t < self.delay or now - self._last < self.interval:
            return
        self._last = now
        self._emit(self._line(t) + (f", {extra}" if extra else ""))

    __call__ = set

    def track(self, items: Iterable[T]) -> Iterator[T]:
        """Iterate over ``items`` counting one per item; the summary line comes at the end."""
        if self.total is None and hasattr(items, "__len__"):
            self.total = len(items)  # type: ignore[arg-type]
        try:
            for it in items:
                yield it
                self.update()
        finally:
            self.close()

    def _line(self, t: float) -> str:
        rate = self.done / t if t > 0 else math.inf
        if self.total:
            left = (self.total - self.done) / rate if rate > 0 else math.inf
            return (f"{self.phase}: {self.done}/{self.total} {self.unit} ({100.0 * self.done / self.total:.0f} %), "
                    f"{rate:.3g} {self.unit}/s, ETA {_duration(left)}")
        return f"{self.phase}: {self.done} {self.unit}, {rate:.3g} {self.unit}/s, {_duration(t)} elapsed"

    def _emit(self, msg: str) -> None:
        self.lines += 1
        self.log.log(self.level, msg)

    # ------------------------------------------------------------------ PETSc
    def ksp_monitor(self, rtol: float | None = None) -> Callable[[Any, int, float], None]:
        """A PETSc KSP monitor ``(ksp, its, rnorm)`` reporting iterations and residuals.

        Args:
            rtol: the relative tolerance the solve aims at; with it the ETA is estimated
                from the convergence rate so far (log residual linear in time).

        Returns:
            The callable for ``ksp.setMonitor``.
        """
        state: dict[str, float] = {}

        def monitor(ksp, its: int, rnorm: float) -> None:
            if its == 0 or "r0" not in state:
                state["r0"] = float(rnorm) if rnorm > 0 else 1.0
            rel = float(rnorm) / state["r0"]
            extra = f"relative residual {rel:.3e}"
            t = self.elapsed
            if rtol is not None and 0 < rel < 1 and t > 0:
                slope = math.log(rel) / t  # log-residual per second (negative)
                extra += f", ETA {_duration(max(0.0, (math.log(rtol) - math.log(rel)) / slope))}"
            self.set(int(its), extra)

        return monitor

    # ------------------------------------------------------------------ context
    def close(self) -> None:
        """Print the final line (only if the phase ran for longer than ``delay``)."""
        if self._closed:
            return
        self._closed = True
        t = self.elapsed
        if t >= self.delay:
            rate = self.done / t if t > 0 else math.inf
            self._emit(f"{self.phase}: done, {self.done} {self.unit} in {_duration(t)} ({rate:.3g} {self.unit}/s)")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------- tables
def peak_memory_mb() -> float:
    """Peak resident memory of this process in MB (``getrusage``; KB on Linux, bytes on macOS)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 ** 2 if sys.platform == "darwin" else r / 1024.0


def format_value(v: Any, digits: int = 4) -> str:
    """A table cell: floats with ``digits`` significant digits, the rest with str()."""
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v == 0.0 or not math.isfinite(v):
            return str(v)
        return f"{v:.{digits}g}"
    try:  # numpy scalars
        import numpy as np

        if isinstance(v, np.integer):
            return str(int(v))
        if isinstance(v, np.floating):
            return format_value(float(v), digits)
    except ImportError:  # pragma: no cover
        pass
    return str(v)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


#: A column of :func:`format_table`: a record key (also the header), ``(key, header)`` or
#: ``(key, header, fmt)`` with ``fmt`` a format spec (``"d"``, ``".2f"``, ``".1%"`` for a
#: fraction in percent) or a callable ``value -> str``.
Column = str | tuple[str, str] | tuple[str, str, str | Callable[[Any], str]]


def _cell(v: Any, fmt: str | Callable[[Any], str] | None, digits: int) -> str:
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if fmt is None:
        return format_value(v, digits)
    return fmt(v) if callable(fmt) else format(v, fmt)


def format_table(records: Sequence[Mapping[str, Any]] | Mapping[str, Any],
                 columns: Sequence[Column] | None = None, digits: int = 4, title: str | None = None) -> str:
    """Aligned text table: the package's one table printer (study rows, sweeps, solve summaries).

    Args:
        records: one mapping per row (columns = the union of the keys in first-seen
            order), or one mapping printed as two columns (quantity, value); nested
            mappings are flattened to ``outer.inner`` keys (``"quantities.-u_z(A)"``).
        columns: columns to show, in order (default all), each a :data:`Column`: a key, or
            ``(key, header)``, or ``(key, header, fmt)``.
        digits: significant digits of floats without a ``fmt``.
        title: a line printed above the table.

    Returns:
        The table: the headers, a rule, one line per record (a missing or None value shows
        as "-", text as it is); columns of numbers right-aligned, the others left-aligned;
        without a final newline.
    """
    if isinstance(records, Mapping):
        flat = _flatten(records)
        rows = [{"quantity": k, "value": v} for k, v in flat.items()]
        specs: list[tuple[str, str, Any]] = [("quantity", "quantity", None), ("value", "value", None)]
    else:
        rows = [_flatten(r) for r in records]
        cols = list(columns) if columns is not None else list(dict.fromkeys(k for r in rows for k in r))
        specs = [(c, c, None) if isinstance(c, str) else (c[0], c[1], c[2] if len(c) > 2 else None) for c in cols]
    cells = [[_cell(r.get(key), fmt, digits) for key, _, fmt in specs] for r in rows]
    numeric = [all(_is_number(r[key]) for r in rows if r.get(key) is not None) for key, _, _ in specs]
    widths = [max([len(h)] + [len(row[i]) for row in cells]) for i, (_, h, _) in enumerate(specs)]

    def line(vals: Sequence[str]) -> str:
        return "  ".join(v.rjust(w) if num else v.ljust(w) for v, w, num in zip(vals, widths, numeric)).rstrip()

    out = ([title] if title else []) + [line([h for _, h, _ in specs]), "  ".join("-" * w for w in widths)]
    out += [line(row) for row in cells]
    return "\n".join(out)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) or _is_np_number(v)


def _is_np_number(v: Any) -> bool:
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        return False
    return isinstance(v, (np.integer, np.floating))


@dataclass
class SolveSummary:
    """What one solve reports, as a dict and as a table.

    Args:
        title: e.g. "hybrid KKT solve".
        dofs: dofs per block ({"FE": 1200, "PD": 30000, "multipliers": 300}).
        times: wall time per phase in s.
        residuals: residual norms / backward errors by name.
        extra: anything else (solver types, iterations, ...).
        memory_mb: peak resident memory (default: measured now).
    """

    title: str = "solve"
    dofs: dict[str, int] = field(default_factory=dict)
    times: dict[str, float] = field(default_factory=dict)
    residuals: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    memory_mb: float = field(default_factory=peak_memory_mb)

    def as_dict(self) -> dict[str, Any]:
        """Flat dict: ``dofs_<block>``, ``time_<phase>``, ``residual_<name>``, ``memory_mb``, extras.

        Names that already start with "residual" or "constraint" stay as they are. No totals
        are added: the blocks and phases a solver reports may overlap (free dofs within all
        dofs, a solve phase within the total time).
        """
        d: dict[str, Any] = {f"dofs_{k}": int(v) for k, v in self.dofs.items()}
        d.update({f"time_{k}": float(v) for k, v in self.times.items()})
        d.update({(k if k.startswith(("residual", "constraint")) else f"residual_{k}"): float(v)
                  for k, v in self.residuals.items()})
        d["memory_mb"] = float(self.memory_mb)
        d.update(self.extra)
        return d

    @classmethod
    def from_info(cls, info: Any, title: str | None = None, **extra: Any) -> SolveSummary:
        """Summary of a solver's info object (duck-typed).

        Reads ``dofs`` (a dict) or ``num_dofs``, ``times``, every float attribute whose name
        starts with ``residual`` or ``constraint``, and ``method``, ``iterations``,
        ``converged_reason`` where present (e.g. :class:`~dolfinx_pdcuf.solvers.SolveInfo`,
        :class:`~dolfinx_pdcuf.coupling.hybrid.HybridSolveInfo`).
        """
        attrs = dict(vars(info)) if hasattr(info, "__dict__") else {}
        dofs = attrs.get("dofs")
        if not isinstance(dofs, Mapping):
            dofs = {"total": attrs["num_dofs"]} if "num_dofs" in attrs else {}
        res = {k: float(v) for k, v in attrs.items()
               if (k.startswith("residual") or k.startswith("constraint")) and isinstance(v, (int, float))}
        more = {k: attrs[k] for k in ("method", "iterations", "converged_reason") if k in attrs}
        inner = attrs.get("solve")
        if inner is not None and hasattr(inner, "iterations"):
            more.setdefault("iterations", inner.iterations)
        more.update(extra)
        return cls(title or f"{attrs.get('method', '')} solve".strip(), dict(dofs), dict(attrs.get("times", {})),
                   res, more)

    def table(self, digits: int = 4) -> str:
        """The summary as an aligned two-column table headed by the title."""
        return format_table(self.as_dict(), digits=digits, title=self.title)

    def __str__(self) -> str:
        return self.table()
