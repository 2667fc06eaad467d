"""Draw a :class:`~hil.dashboard.snapshot.DashboardSnapshot` with rich (pure: no I/O, no clock).

:func:`render` returns a renderable; the live display prints it, tests print it on a
capture console. Compact layout below :data:`WIDE_MIN` columns (fits 80 x 24), a
two-column layout with the full per-identifier frame table and longer trend lines above.
Values whose last update is older than the snapshot's ``stale_after`` are dimmed and
tagged ``stale``; never-received values show ``—``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from rich import box
from rich.console import Group
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from hil.dashboard.snapshot import CommandKind, Reading
from hil.link.frames import NodeRole, NodeState

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rich.console import RenderableType

    from hil.dashboard.snapshot import (
        DashboardSnapshot,
        FrameRow,
        NodeStatus,
        WindowStats,
    )

WIDE_MIN = 132
"""Columns from which the wide layout (estimates, frame table) is used."""
FRAMES_WIDTH = 58
"""Columns of the frame table panel in the wide layout."""
BACKLOG_SHOWN = 1000
"""Queued frames from which the footer says the display is falling behind."""
SPARK_CHARS = "▁▂▃▄▅▆▇█"
MISSING = "—"
STALE_STYLE = "dim"

_SHORT_NAMES = {
    "Measurement": "Meas",
    "GateCommand": "Gate",
    "PwmCommand": "Pwm",
    "BenchControl": "Ctrl",
    "PlantHeartbeat": "HB plant",
    "FirmwareHeartbeat": "HB fw",
    "FirmwareTelemetryPosition": "Tel pos",
    "FirmwareTelemetrySpeed": "Tel spd",
    "FirmwareTelemetryStep": "Tel step",
    "PlantTruthPosition": "Truth pos",
    "PlantTruthCurrent": "Truth cur",
}
_TERSE_NAMES = {
    "Measurement": "meas",
    "GateCommand": "gate",
    "PwmCommand": "pwm",
    "BenchControl": "ctrl",
    "PlantHeartbeat": "hb.p",
    "FirmwareHeartbeat": "hb.f",
    "FirmwareTelemetryPosition": "tel.pos",
    "FirmwareTelemetrySpeed": "tel.spd",
    "FirmwareTelemetryStep": "tel.step",
    "PlantTruthPosition": "x.pos",
    "PlantTruthCurrent": "x.cur",
}
_EVENT_FRAMES = frozenset({"BenchControl"})
"""Frames sent on events, not periodically: left out of the compact rate list."""
_STATE_STYLE = {
    NodeState.RUNNING: "bold green",
    NodeState.READY: "green",
    NodeState.IDLE: "cyan",
    NodeState.INIT: "cyan",
    NodeState.STOPPED: "yellow",
    NodeState.SAFE_STATE: "bold red",
    NodeState.FAULT: "bold red",
}


# --------------------------------------------------------------------- formatting
def sparkline(values: Sequence[float], width: int) -> str:
    """A trend line of the last ``width`` finite values (``▁`` = min, ``█`` = max).

    Examples
    --------
    >>> sparkline([0.0, 1.0, 2.0, 3.0], 4)
    '▁▃▆█'
    >>> sparkline([], 3)
    '   '
    """
    data = [v for v in values if math.isfinite(v)][-width:] if width > 0 else []
    if not data:
        return " " * max(width, 0)
    lo, hi = min(data), max(data)
    top = len(SPARK_CHARS) - 1
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        line = SPARK_CHARS[top // 2] * len(data)
    else:
        line = "".join(SPARK_CHARS[round((v - lo) / (hi - lo) * top)] for v in data)
    return line.ljust(width)


def fmt_seconds(value: float) -> str:
    """A duration with a unit that keeps 3 significant digits: µs, ms or s.

    Examples
    --------
    >>> fmt_seconds(312e-6), fmt_seconds(1.2e-3), fmt_seconds(2.5)
    ('312 µs', '1.20 ms', '2.50 s')
    """
    if not math.isfinite(value):
        return MISSING
    us = abs(value) * 1e6
    if round(us, 1) < 99.95:
        return f"{value * 1e6:.1f} µs"
    if round(us) < 999.5:
        return f"{value * 1e6:.0f} µs"
    ms = us / 1e3
    if round(ms, 2) < 9.995:
        return f"{value * 1e3:.2f} ms"
    if round(ms, 1) < 999.95:
        return f"{value * 1e3:.1f} ms"
    return f"{value:.2f} s" if abs(value) < 100 else f"{value:.0f} s"


def fmt_rate(hz: float) -> str:
    """Frames (or events) per second, e.g. ``1.26k/s``."""
    if not math.isfinite(hz):
        return MISSING
    if round(hz) >= 9995:
        return f"{hz / 1e3:.1f}k/s"
    if round(hz) >= 1000:
        return f"{hz / 1e3:.2f}k/s"
    return f"{hz:.1f}/s" if round(hz, 1) < 100 else f"{hz:.0f}/s"


def fmt_age(age: float) -> str:
    """Time since an update, compact (``0.05s``, ``12s``, ``never``)."""
    if math.isinf(age):
        return "never"
    if age < 10:
        return f"{age:.2f}s" if age < 1 else f"{age:.1f}s"
    return f"{age:.0f}s"


def value_text(r: Reading, fmt: str, unit: str = "", *, scale: float = 1.0) -> Text:
    """A reading as text, ``—`` if never received, dimmed when stale."""
    if not r.seen or not math.isfinite(r.value):
        return Text(MISSING, style="dim")
    text = format(r.value * scale, fmt) + (f" {unit}" if unit else "")
    return Text(text, style=STALE_STYLE if r.stale else "")


def _stale_tag(*readings: Reading) -> Text:
    seen = [r for r in readings if r.seen]
    if not seen:
        return Text("")
    if any(r.stale for r in seen):
        return Text(f"stale {fmt_age(max(r.age for r in seen))}", style="dim italic")
    return Text("")


def _cell(text: Text, width: int) -> Text:
    """``text`` right-aligned in ``width`` cells; never cut."""
    gap = width - text.cell_len
    if gap <= 0:
        return text
    out = Text(" " * gap)
    out.append_text(text)
    return out


class _Rows:
    """Fixed-width columns as plain Text lines (a Table would measure every cell on every
    refresh: ~2 ms per draw for the motion panel alone)."""

    def __init__(self, widths: Sequence[int]) -> None:
        self.widths = widths
        self.lines: list[Text] = []

    def add_row(self, label: str, *cells: Text) -> None:
        line = Text(label.ljust(self.widths[0]), style="bold", no_wrap=True,
                    overflow="ellipsis")
        for width, cell in zip(self.widths[1:], cells, strict=False):
            line.append(" ")
            line.append_text(_cell(cell, width) if width > 0 else cell)
        self.lines.append(line)

    def renderable(self) -> Group:
        return Group(*self.lines)


def _motion(s: DashboardSnapshot, spark: int, *, estimates: bool) -> Group:
    # label, value, ref, [est], error, [trend], age (0: as long as it is)
    widths = [5, 13, 12, *([12] if estimates else []), 16, *([-spark] if spark else []), 0]
    t = _Rows([w if w >= 0 else 0 for w in widths])
    tr = s.trends
    blank = Text("")

    def row(label: str, cells: tuple[Text, Text | None, Text | None, Text], trend: str,
            *rs: Reading) -> None:
        value, ref, est, err = cells
        if estimates:
            mid = [ref or blank, est or blank]
        else:
            mid = [ref if ref is not None else est or blank]
        extra = [Text(sparkline(tr.get(trend, ()), spark), style="cyan")] if spark else []
        t.add_row(label, value, *mid, err, *extra, _stale_tag(*rs))

    err_theta = value_text(s.theta_error, "+.3f", "mrad", scale=1e3)
    if s.theta_error.seen and not s.tracking_paired:
        err_theta.append("≈", style="yellow")
    row("θ", (value_text(s.theta, ".4f", "rad"), _prefixed("ref", s.theta_ref, ".4f"),
              _prefixed("est", s.theta_hat, ".4f"), _prefixed("e", err_theta)),
        "theta_error", s.theta, s.theta_ref)
    row("ω", (value_text(s.omega, ".2f", "rad/s"), _prefixed("ref", s.omega_ref, ".2f"),
              _prefixed("est", s.omega_hat, ".2f"),
              _prefixed("e", value_text(s.omega_error, "+.3f", "rad/s"))),
        "omega", s.omega, s.omega_ref)
    row("T_l", (value_text(s.t_load, ".3f", "N·m"), None,
                _prefixed("est", s.t_load_hat, ".3f"),
                _prefixed("e", value_text(s.t_load_error, "+.3f", "N·m"))),
        "t_load_hat", s.t_load, s.t_load_hat)
    row("i_dq", (value_text(s.i_d, "+.2f", "A"), value_text(s.i_q, "+.2f", "A"), None, blank),
        "i_q", s.i_d, s.i_q)
    row("i_abc", (value_text(s.i_a, "+.2f", "A"), value_text(s.i_b, "+.2f", "A"), None,
                  _prefixed("c", s.i_c, "+.2f", "A")), "", s.i_a)
    cmd, sw = _command(s)
    cmd_age = (Reading(float(s.vector or 0), s.command_age, s.command_stale)
               if s.command_kind is not CommandKind.NONE else Reading())
    row("cmd", (cmd, sw, None, _switch_freq(s)), "", cmd_age)
    row("t_fw", (value_text(s.compute_us, ".1f", "µs"),
                 _prefixed("p99", _us(s.compute.p99, s.compute.stale)),
                 _prefixed("cost", s.cost, ".3g") if estimates else None,
                 _prefixed("max", _us(s.compute.max, s.compute.stale))),
        "compute", s.compute_us)
    return t.renderable()


def _prefixed(prefix: str, body: Reading | Text, fmt: str = "", unit: str = "") -> Text:
    inner = body if isinstance(body, Text) else value_text(body, fmt, unit)
    out = Text(prefix + " ", style="dim")
    out.append(inner)
    return out


def _us(value: float, stale: bool) -> Text:
    if not math.isfinite(value):
        return Text(MISSING, style="dim")
    return Text(f"{value:.1f} µs", style=STALE_STYLE if stale else "")


def _command(s: DashboardSnapshot) -> tuple[Text, Text]:
    style = STALE_STYLE if s.command_stale else ""
    if s.command_kind is CommandKind.GATE and s.vector is not None:
        v = s.vector
        cmd = Text(f"V{v} {v >> 2}{(v >> 1) & 1}{v & 1}", style=style or "bold")
    elif s.command_kind is CommandKind.PWM and s.duties is not None:
        cmd = Text("PWM " + "/".join(f"{d:.2f}" for d in s.duties), style=style or "bold")
    else:
        cmd = Text(MISSING, style="dim")
    if s.command_kind is CommandKind.PWM:
        sw = Text("PWM", style="dim")
    elif math.isfinite(s.switching_rate_hz):
        sw = Text(f"{fmt_rate(s.switching_rate_hz)} comm", style=style)
    else:
        sw = Text(MISSING, style="dim")
    return cmd, sw


def _switch_freq(s: DashboardSnapshot) -> Text:
    if s.command_kind is not CommandKind.GATE or not math.isfinite(s.commutations_per_period):
        return Text("")
    if math.isfinite(s.switching_frequency_hz):
        return _prefixed("f_sw", Text(f"{s.switching_frequency_hz / 1e3:.2f} kHz"))
    return Text(f"{s.commutations_per_period:.2f}/period", style="dim")


def _window(label: str, w: WindowStats, *, jitter: bool = False) -> Text:
    out = Text(f"{label:<8}", style="bold")
    if w.count == 0:
        out.append(MISSING, style="dim")
        return out
    style = STALE_STYLE if w.stale else ""
    out.append(f"p50 {fmt_seconds(w.p50)}", style=style)
    if jitter:
        out.append(f"  jitter σ {fmt_seconds(w.std)}", style=style)
        out.append(f"  max {fmt_seconds(w.max)}", style=style)
    else:
        out.append(f"  p99 {fmt_seconds(w.p99)}", style=style)
        out.append(f"  max {fmt_seconds(w.max)}", style=style)
    out.append(f"  n={w.count}", style="dim")
    if w.stale:
        out.append(f"  stale {fmt_age(w.age)}", style="dim italic")
    return out


def _timing(s: DashboardSnapshot, spark: int) -> Group:
    lat = _window("latency", s.latency)
    if s.commands_answered:
        lat.append("  late ")
        lat.append(str(s.commands_late), style="bold red" if s.commands_late else "green")
    if spark:
        lat.append("  ")
        lat.append(sparkline(s.trends.get("latency", ()), min(spark, 16)), style="cyan")
    per = _window("period", s.period, jitter=True)
    if s.nominal_period and s.period.count:
        err = s.period.p99 - s.nominal_period
        per.append(f"  p99 err {fmt_seconds(err)}", style="")
    k = s.link
    link = Text("link    ", style="bold")
    for name, count in (("lost", k.lost), ("dup", k.duplicate), ("ooo", k.out_of_order),
                        ("corrupt", k.corrupt), ("unknown", k.unknown_id)):
        link.append(f"{name} ")
        link.append(str(count), style="bold red" if count else "green")
        link.append("  ")
    if k.error_frames:
        link.append("err frames ")
        link.append(str(k.error_frames), style="bold red")
        link.append("  ")
    if s.dropped:
        link.append("display dropped ")
        link.append(str(s.dropped), style="bold yellow")
    bus = Text("bus     ", style="bold")
    bus.append(f"{fmt_rate(s.frame_rate_hz).replace('/s', '')} frames/s  " if s.frames
               else f"{MISSING} frames/s  ")
    bus.append("load ")
    if s.bus_load is None:
        bus.append(s.bus_description, style="dim")
    else:
        best = s.bus_load_best if s.bus_load_best is not None else s.bus_load
        load_style = "bold red" if s.bus_load > 0.8 else ("yellow" if s.bus_load > 0.5 else "")
        bus.append(f"{best * 100:.1f}–{s.bus_load * 100:.1f} %", style=load_style)
        bus.append(f" of {s.bus_description}", style="dim")
    if s.control is not None:
        bus.append(f"  last control {s.control} {fmt_age(s.control_age)} ago", style="dim")
    return Group(lat, per, link, bus)


def node_line(n: NodeStatus | None, role: NodeRole) -> Text:
    """One node's heartbeat: state, faults (``FAULT: NO_COMMAND``), uptime, age."""
    out = Text(f"{role.name.lower():<9}", style="bold", no_wrap=True, overflow="ellipsis")
    if n is None:
        out.append("no heartbeat yet", style="dim")
        return out
    dim = n.stale
    out.append(f"{n.state.name:<10} ", style=STALE_STYLE if dim else _STATE_STYLE[n.state])
    names = n.fault_names
    if names:
        out.append("FAULT: " + ", ".join(names), style="bold white on red" if not dim else "dim")
        out.append(" ")
    elif n.state in (NodeState.FAULT, NodeState.SAFE_STATE):
        out.append("FAULT ", style="bold white on red")
    else:
        out.append("no faults ", style=STALE_STYLE if dim else "green")
    if not n.dbc_ok:
        out.append("DBC MISMATCH ", style="bold white on red")
    out.append(f"up {n.uptime:.1f}s  hb {fmt_age(n.age)} ago", style="dim")
    if dim:
        out.append("  stale", style="dim italic")
    return out


def _nodes(s: DashboardSnapshot) -> list[Text]:
    by_role = {n.role: n for n in s.nodes}
    lines = [node_line(by_role.get(role), role) for role in (NodeRole.PLANT, NodeRole.FIRMWARE)]
    lines += [node_line(n, n.role) for n in s.nodes
              if n.role not in (NodeRole.PLANT, NodeRole.FIRMWARE)]
    return lines


def _frames_compact(rows: Sequence[FrameRow], width: int) -> Text:
    out = Text("frames/s ", style="bold")
    used = len(out)
    if rows and all(r.stale for r in rows):
        out.append(f"all stale, last frame {fmt_age(min(r.age for r in rows))} ago",
                   style="dim italic")
        return out
    for r in rows:
        if r.name in _EVENT_FRAMES:
            continue
        name = _TERSE_NAMES.get(r.name, f"{r.frame_id:#05x}" if r.name == "?" else r.name)
        rate = fmt_rate(r.rate_hz).removesuffix("/s")
        item = f"{name} {rate}" + (" stale" if r.stale else "")
        if used > 9 and used + len(item) + 2 > width:
            out.append("\n" + " " * 9)
            used = 9
        elif used > 9:
            out.append("  ")
            used += 2
        out.append(item, style=STALE_STYLE if r.stale else "")
        used += len(item)
    if not rows:
        out.append("no frames yet", style="dim")
    return out


def _frames_table(rows: Sequence[FrameRow]) -> Table:
    t = Table(box=box.SIMPLE_HEAD, padding=(0, 1), show_edge=False, expand=True, pad_edge=False)
    t.add_column("id", no_wrap=True)
    t.add_column("frame", no_wrap=True, overflow="ellipsis")
    t.add_column("count", justify="right", no_wrap=True)
    t.add_column("rate", justify="right", no_wrap=True)
    t.add_column("age", justify="right", no_wrap=True)
    t.add_column("load", justify="right", no_wrap=True)
    for r in rows:
        style = STALE_STYLE if r.stale else ""
        load = "n/a" if r.load is None else f"{r.load * 100:.2f} %"
        age = fmt_age(r.age) + (" stale" if r.stale else "")
        name = _SHORT_NAMES.get(r.name, r.name)
        t.add_row(f"{r.frame_id:#05x}", name, str(r.count), fmt_rate(r.rate_hz), age, load,
                  style=style)
    if not rows:
        t.add_row("", Text("no frames yet", style="dim"), "", "", "", "")
    return t


def _header(s: DashboardSnapshot) -> Table:
    t = Table.grid(expand=True)
    t.add_column(no_wrap=True, overflow="ellipsis")
    t.add_column(justify="right", no_wrap=True)
    left = Text("HIL dashboard", style="bold")
    if s.title:
        left.append(f" · {s.title}")
    left.append(f" · node {s.node_id} · {fmt_age(s.elapsed).replace('s', ' s')}", style="dim")
    right = (Text(" ⏸ PAUSED ", style="bold black on yellow") if s.paused
             else Text("● live", style="bold green"))
    t.add_row(left, right)
    return t


def _footer(s: DashboardSnapshot) -> Text:
    out = Text("q", style="bold")
    out.append(" quit  ")
    out.append("p", style="bold")
    out.append(" resume  " if s.paused else " pause  ")
    out.append("r", style="bold")
    out.append(" reset stats", style="")
    out.append(f"   stale after {s.stale_after:g} s", style="dim")
    if s.paused:
        out.append("   PAUSED: display frozen", style="bold yellow")
    if s.backlog > BACKLOG_SHOWN:
        out.append(f"   behind: {s.backlog} frames queued", style="yellow")
    return out


# --------------------------------------------------------------------- entry point
def render(snapshot: DashboardSnapshot, *, width: int | None = None) -> RenderableType:
    """The whole dashboard for one snapshot.

    Parameters
    ----------
    snapshot : DashboardSnapshot
        What to show (from :meth:`DashboardState.snapshot`).
    width : int, optional
        Terminal columns; below :data:`WIDE_MIN` (or None) the compact layout, which
        fits 80 x 24.

    Examples
    --------
    >>> from io import StringIO
    >>> from rich.console import Console
    >>> from hil.dashboard.state import DashboardState
    >>> from hil.link.codec import Codec
    >>> console = Console(file=StringIO(), width=80, color_system=None)
    >>> console.print(render(DashboardState(Codec(), clock=lambda: 0.0).snapshot(), width=80))
    >>> "no heartbeat yet" in console.file.getvalue()
    True
    """
    s = snapshot
    wide = width is not None and width >= WIDE_MIN
    cols = width or 80
    if not wide:
        inner = cols - 4
        spark = max(0, min(24, inner - 68))
        motion = Panel(_motion(s, spark, estimates=False), title="motion", title_align="left",
                       box=box.ROUNDED, padding=(0, 1))
        timing = Panel(_timing(s, 0), title="timing (bus receive times) & link",
                       title_align="left", box=box.ROUNDED, padding=(0, 1))
        nodes = Panel(Group(*_nodes(s), _frames_compact(s.frames, inner)),
                      title="nodes & frames", title_align="left", box=box.ROUNDED,
                      padding=(0, 1))
        return Group(_header(s), motion, timing, nodes, _footer(s))
    spark = max(8, min(40, cols - 4 - 82))
    motion = Panel(_motion(s, spark, estimates=True), title="motion", title_align="left",
                   box=box.ROUNDED, padding=(0, 1))
    left = Group(
        Panel(_timing(s, 16), title="timing (bus receive times) & link", title_align="left",
              box=box.ROUNDED, padding=(0, 1)),
        Panel(Group(*_nodes(s)), title="nodes", title_align="left", box=box.ROUNDED,
              padding=(0, 1)),
    )
    frames = Panel(_frames_table(s.frames), title="frames", title_align="left",
                   box=box.ROUNDED, padding=(0, 1))
    grid = Table.grid(expand=True)
    grid.add_column(ratio=1)
    grid.add_column(width=FRAMES_WIDTH)
    grid.add_row(left, frames)
    return Group(_header(s), motion, grid, _footer(s))
