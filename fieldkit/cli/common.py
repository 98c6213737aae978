"""Helpers shared by the commands: output checks, JSON printing, progress, the role flags."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from fieldkit.io.mapping import TopicMapping

__all__ = ["check_output", "check_writable", "print_json", "progress_after", "topic_mapping", "role_options", "ROLE_FLAGS",
           "print_capabilities", "finding_line"]

#: The role flags of the commands that read a recording: role -> help text (``--odom TOPIC`` ...).
ROLE_FLAGS: dict[str, str] = {
    "odom": "nav_msgs/Odometry topic of the vessel state.",
    "pose": "PoseStamped / PoseWithCovarianceStamped topic.",
    "twist": "TwistStamped topic (body-frame velocities).",
    "thrust": "Float32/Float64MultiArray topic of f1..f4 [N].",
    "reference": "Reference Odometry / PoseStamped topic.",
    "imu": "sensor_msgs/Imu topic.",
}

_F = TypeVar("_F", bound=Callable[..., Any])


def check_writable(path: Path) -> Path:
    """Fail before any work if ``path`` cannot be created."""
    from fieldkit.atomic.owner import cannot_write, check_parent

    path = Path(path)
    check_parent(path)
    if path.is_dir() and any(path.iterdir()):
        raise cannot_write(path, "it is a non-empty directory")
    return path


def print_json(obj: Any) -> None:
    """Print ``obj`` as strict JSON (NaN/Inf as null, see :mod:`fieldkit.jsonutil`)."""
    from fieldkit.jsonutil import dumps

    sys.stdout.write(dumps(obj))


def finding_line(finding: dict) -> str:
    """A finding as one escaped line ``  [severity] kind topic: detail``."""
    from fieldkit.safe_text import escape

    return (f"  [{escape(finding['severity'])}] {escape(finding['kind'])} {escape(finding.get('topic') or '')}: "
            f"{escape(finding['detail'])}")


_TABLE_TITLE = "What this recording can answer"


def print_capabilities(rows: Any) -> None:
    """Print a :class:`~fieldkit.io.capability.CapabilityTable` as a table: each analysis, yes or no, why and the fix.

    Topic names come from the recording: escaped for the terminal (and for Rich markup), so a ``[thrust]`` in a
    fix, or a control character in a topic name, prints as written. On a terminal Rich draws it (in colour, to
    the terminal's width); piped or logged, the same box is drawn by :func:`_plain_table` at 120 columns, so a
    command whose output is read by a program does not import Rich.
    """
    from fieldkit.safe_text import escape

    last = "why not, and the fix" if any(not r.ok for r in rows) else "uses"
    cells = [(r.name, "yes" if r.ok else "no", escape(r.detail if r.ok else r.detail + (f"; {r.fix}" if r.fix else "")))
             for r in rows]
    if not sys.stdout.isatty():
        sys.stdout.write(_plain_table(_TABLE_TITLE, ("analysis", "", last), cells, 120))
        return
    from rich.console import Console
    from rich.markup import escape as markup_escape
    from rich.table import Table

    console = Console(highlight=False, soft_wrap=False)
    table = Table(title=_TABLE_TITLE, title_justify="left", show_lines=False)
    table.add_column("analysis", no_wrap=True)
    table.add_column("", no_wrap=True)
    table.add_column(last)
    for name, ok, text in cells:
        table.add_row(name, "[green]yes[/]" if ok == "yes" else "[red]no[/]", markup_escape(text))
    console.print(table)


def _plain_table(title: str, head: tuple[str, str, str], cells: list[tuple[str, str, str]], width: int) -> str:
    """Rich's heavy-head box as plain text: two fixed columns and a last one word-wrapped to fit ``width``."""
    import textwrap

    w0 = max(len(c[0]) for c in [head, *cells])
    w1 = max(len(c[1]) for c in [head, *cells])
    w2 = min(max(len(c[2]) for c in [head, *cells]), max(10, width - w0 - w1 - 10))
    widths = (w0, w1, w2)

    def line(left: str, mid: str, right: str, fill: str) -> str:
        return left + mid.join(fill * (w + 2) for w in widths) + right + "\n"

    def row(cols: tuple[str, str, str], bar: str) -> str:
        wrapped = textwrap.wrap(cols[2], w2, break_on_hyphens=False) or [""]
        out = ""
        for k, text in enumerate(wrapped):
            first = (cols[0], cols[1]) if k == 0 else ("", "")
            out += bar + bar.join(f" {t:<{w}} " for t, w in zip((*first, text), widths)) + bar + "\n"
        return out

    total = sum(widths) + 3 * 2 + 4
    return (f"{title:<{total}}\n" + line("┏", "┳", "┓", "━") + row(head, "┃") + line("┡", "╇", "┩", "━")
            + "".join(row(c, "│") for c in cells) + line("└", "┴", "┘", "─"))


@contextmanager
def progress_after(description: str, delay_s: float = 1.0, enabled: bool = True) -> Iterator[Callable[[float], None]]:
    """Yield a ``callback(fraction)`` that shows a progress bar once work has taken ``delay_s``.

    Only on an interactive terminal: piped or logged output stays clean.
    """
    enabled = enabled and sys.stderr.isatty()
    start = time.perf_counter()
    state: dict[str, Any] = {}

    def callback(fraction: float) -> None:
        if not enabled:
            return
        if "bar" not in state:
            if time.perf_counter() - start < delay_s:
                return
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TimeRemainingColumn

            bar = Progress("[progress.description]{task.description}", BarColumn(), "{task.percentage:>3.0f}%",
                           TimeRemainingColumn(), console=Console(stderr=True), transient=True)
            bar.start()
            state["bar"], state["task"] = bar, bar.add_task(description, total=1.0)
        state["bar"].update(state["task"], completed=fraction)

    try:
        yield callback
    finally:
        if "bar" in state:
            state["bar"].stop()


def topic_mapping(path: Path | None = None, **roles: str | None) -> TopicMapping:
    """The mapping file at ``path`` (or none) with single roles overridden by CLI flags (``odom=...``)."""
    from fieldkit.io.mapping import TopicMapping, load_mapping

    base = load_mapping(path) if path else TopicMapping()
    return base.with_overrides(**roles)


def role_options(*roles: str) -> Callable[[_F], _F]:
    """Add the ``--<role> TOPIC`` flags of :data:`ROLE_FLAGS` to a command, after its ``mapping`` option.

    The decorated command takes a ``roles`` argument instead: ``{role: topic or None}``,
    ready for :func:`topic_mapping`. One list of flags serves every command that reads a
    recording, so their names and help stay the same.
    """
    unknown = [r for r in roles if r not in ROLE_FLAGS]
    if unknown:
        raise ValueError(f"no role flag for {unknown}")

    def decorate(command: _F) -> _F:
        import functools
        import inspect

        import typer

        sig = inspect.signature(command)
        params = [p for p in sig.parameters.values() if p.name != "roles"]
        flags = [inspect.Parameter(r, inspect.Parameter.KEYWORD_ONLY, annotation=str | None,
                                   default=typer.Option(None, f"--{r}", help=ROLE_FLAGS[r])) for r in roles]
        at = next((i + 1 for i, p in enumerate(params) if p.name == "mapping"), len(params))
        params = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in params[:at]] + flags + [
            p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in params[at:]]

        @functools.wraps(command)
        def wrapper(**kwargs: Any) -> Any:
            picked = {r: kwargs.pop(r) for r in roles}
            return command(**kwargs, roles=picked)

        wrapper.__signature__ = sig.replace(parameters=params)  # type: ignore[attr-defined]
        return wrapper  # type: ignore[return-value]

    return decorate


def check_output(out: Path, inputs: list[Path | None], file: bool = False) -> Path:
    """Fail before any work if ``out`` overlaps an input; with ``file``, also if it cannot be written.

    Folder outputs are checked by the library function that replaces them.
    """
    from fieldkit.atomic.store import check_not_input
    from fieldkit.inputs import refuse_special

    refuse_special(out, "output")  # a FIFO would block whatever opens it, a device must never be replaced
    check_not_input(out, inputs)
    return check_writable(out) if file else out


def option_in_range(flag: str, value: float | None, low: float, high: float, unit: str = "",
                    low_open: bool = False) -> None:
    """Refuse ``value`` of option ``flag`` outside ``[low, high]`` (``(low, high]`` with ``low_open``).

    :func:`fieldkit.validate.check_number` with the flag as the name (an option left out, None, passes).
    """
    from fieldkit.validate import check_number

    if value is not None:
        check_number(flag, value, low, high, unit, low_open=low_open)
