"""The status block at the top of the console: one HTML string built from a snapshot, the loop rates and notes.

The robot's health (``Snapshot.health``, a :class:`core.health.Health`) colours the block: its left edge and the
HEALTH badge are green, amber or red by the worst gauge, the badge names the gauges at that level, and the health
row shows every gauge's value on its own level's colour.
"""

from __future__ import annotations

import html
import math

from app.pipeline import ObserverKind, Snapshot, why_still
from app.runtime import LoopStats
from core.health import Gauge, Health, Level


def _badge(text: str, background: str, colour: str = "#fff") -> str:
    return (
        f'<span style="background:{background};color:{colour};border-radius:4px;padding:1px 7px;'
        f'font-weight:600;margin-right:4px;white-space:nowrap">{html.escape(text)}</span>'
    )


_STATE_COLOURS = {"OK": "#2e7d32", "PREDICTED": "#f9a825", "SUSPECT": "#ef6c00", "LOST": "#c62828"}


def _row(label: str, value: str) -> str:
    return (
        f'<tr><td style="color:#667;padding:1px 8px 1px 0;white-space:nowrap">{html.escape(label)}</td>'
        f"<td>{value}</td></tr>"
    )


#: (background, text) per health level: the status block's edge, the HEALTH badge and each gauge's chip.
LEVEL_COLOURS: dict[Level, tuple[str, str]] = {
    Level.OK: ("#2e7d32", "#fff"),
    Level.AMBER: ("#f9a825", "#212121"),
    Level.RED: ("#c62828", "#fff"),
}

#: How each gauge is named on screen.
GAUGE_LABELS: dict[str, str] = {
    "stationary_camera": "stationary cam",
    "mobile_camera": "mobile cam",
    "odometry": "odometry",
    "plan": "plan",
    "fix": "last fix",
    "link": "link",
    "battery": "battery",
}


def gauge_text(name: str, gauge: Gauge) -> str:
    """One gauge as the operator reads it, e.g. ``odometry 0.42 s``, ``link 4 ms``, ``battery 23.1 V``.

    Not measured: the plan and the fix are ``idle`` (nothing to plan for, not tracking), the link ``n/a`` (no
    link), anything else ``–``. A
    value that is not a finite number reads ``?``.
    """
    label = GAUGE_LABELS[name]
    value = gauge.value
    if value is None:
        return f"{label} {'idle' if name in ('plan', 'fix') else 'n/a' if name == 'link' else '–'}"
    if not math.isfinite(value):
        return f"{label} ?"
    if name == "battery":
        return f"{label} {value:.1f} V"
    if name == "link":
        return f"{label} {value * 1e3:.0f} ms"
    return f"{label} {value:.1f} s"


def health_summary(health: Health) -> tuple[Level, str]:
    """The worst level and the badge's text: ``HEALTH OK``, or the level and the gauges at it, e.g.
    ``RED: link 900 ms, battery 21.0 V``."""
    level = health.level
    if level is Level.OK:
        return level, "HEALTH OK"
    worst = [gauge_text(name, gauge) for name, gauge in health.gauges() if gauge.level is level]
    return level, f"{level.name}: {', '.join(worst)}"


def health_html(health: Health) -> str:
    """The health row: every gauge, OK ones in grey text, AMBER and RED ones on their colour."""
    chips = []
    for name, gauge in health.gauges():
        text = html.escape(gauge_text(name, gauge))
        if gauge.level is Level.OK:
            chips.append(f'<span style="color:#556;margin-right:6px;white-space:nowrap">{text}</span>')
        else:
            background, colour = LEVEL_COLOURS[gauge.level]
            chips.append(_badge(text, background, colour))
    return " ".join(chips)  # break between chips, never inside one


def mode_text(snap: Snapshot) -> str:
    """The one-word mode: E-STOPPED, TELEOP, TRACKING, STOPPING (decelerating after a stop) or IDLE."""
    if snap.estopped:
        return "E-STOPPED"
    if snap.teleop:
        return "TELEOP"
    if snap.tracking:
        return "TRACKING"
    if snap.command.v != 0.0 or snap.command.omega != 0.0:
        return "STOPPING"
    return "IDLE"


def status_html(
    snap: Snapshot | None,
    stats: dict[str, LoopStats],
    notes: tuple[str, ...] = (),
    scene_name: str = "",
) -> str:
    """The status block: mode, decision-tree leaf and ordering, target, robot link, loop rates, notes."""
    if snap is None:
        return "<div>Starting…</div>"
    mode = mode_text(snap)
    colours = {"E-STOPPED": "#c62828", "TELEOP": "#6a1b9a", "TRACKING": "#2e7d32", "STOPPING": "#ef6c00",
               "IDLE": "#607d8b"}
    leaf = snap.decision.leaf.value if snap.decision is not None else "–"
    est = snap.estimate
    if est is None or est.position is None:
        target = _badge("NO FIX", "#9e9e9e") + html.escape(est.reason if est is not None else "no estimate yet")
    else:
        k = f" κ {est.kappa:.3g}" if est.kappa is not None else ""
        target = (_badge(est.state.value, _STATE_COLOURS[est.state.value]) +
                  f"({est.position[0]:.2f}, {est.position[1]:.2f}) m{k} · last fix {est.fix_age(snap.stamp):.1f} s ago")
        target += "" if est.ok else " · " + html.escape(est.reason)
    if snap.aim is not None and snap.aim.reason:
        target += f'<br><span style="color:#667">{html.escape(snap.aim.reason)}</span>'
    if snap.truth_subject is not None and est is not None and est.ok and est.position is not None:
        err = math.dist(est.position, snap.truth_subject)
        target += f' <span style="color:#667">· error {err * 100:.1f} cm</span>'
    rs = snap.robot_status
    link = _badge("LINK OK", "#2e7d32") if rs.link_ok else _badge("LINK LOST", "#c62828")
    robot = link + html.escape(rs.message)
    if rs.bumper:
        robot += " " + _badge("BUMPER", "#ef6c00")
    if rs.fault:
        robot += " " + _badge("FAULT", "#c62828") + html.escape(rs.fault)
    if snap.pose is not None:
        robot += (
            f'<br><span style="color:#667">({snap.pose.x:.2f}, {snap.pose.y:.2f}) m, '
            f"{math.degrees(snap.pose.yaw):.0f}° · v {snap.command.v:+.2f} m/s ω {snap.command.omega:+.2f} rad/s</span>"
        )
    v = snap.decision.lyapunov if snap.decision is not None else math.nan
    plan = snap.plan
    planned = (
        f"V = {v:.3g} ({html.escape(snap.decision.running or '–')})"
        if snap.decision is not None and math.isfinite(v) else "V –"
    )
    if plan is not None:
        planned += f" · sweeps {sum(plan.sweeps.values())}" + ("" if plan.converged else " (not converged)")
    loops = " · ".join(
        f"{s.name} {s.hz:.1f}/{s.target_hz:g} Hz p95 {s.p95_ms:.1f} ms" + (f" ⚠{s.errors}" if s.errors else "")
        for s in stats.values()
    )
    still = why_still(snap)
    rows = [
        _row("still", html.escape(still.value) if still is not None else "moving"),
        _row("decision", f"<code>{html.escape(leaf)}</code> under <b>{html.escape(snap.settings.ordering.symbol)}</b>"),
        _row("potential", planned),
        _row("target", target),
        _row("robot", robot),
        _row("health", health_html(snap.health)),
        _row("loops", f'<span style="font-size:11px">{html.escape(loops)}</span>'),
    ]
    level, summary = health_summary(snap.health)
    edge = LEVEL_COLOURS[level][0]
    head = _badge(mode, colours[mode]) + _badge(summary, *LEVEL_COLOURS[level])
    if snap.estop is not None:
        head += (f'<span style="color:#c62828;font-weight:600">{html.escape(snap.estop.reason)}; press “Reset '
                 'E-STOP” to re-arm</span>')
    if scene_name:
        head += f'<span style="color:#667;float:right">{html.escape(scene_name)}</span>'
    note_html = "".join(
        f'<div style="background:#fff8e1;border-left:3px solid #f9a825;padding:2px 6px;margin-top:4px;'
        f'font-size:12px">{html.escape(n)}</div>'
        for n in notes
    )
    return (
        f'<div style="font-size:13px;line-height:1.45;border-left:4px solid {edge};padding-left:6px" '
        f'data-health="{level.name}"><div style="margin-bottom:4px">{head}</div>'
        f'<table style="border-collapse:collapse">{"".join(rows)}</table>{note_html}</div>'
    )


_KIND_COLOURS = {"estop": "#c62828", "fault": "#c62828", "refused": "#ef6c00", "link": "#6a1b9a",
                 "settings": "#1565c0", "reset": "#2e7d32"}


def events_html(entries: list[dict]) -> str:
    """The console's event panel: the newest entries first, one line each (time, kind, message), all escaped."""
    if not entries:
        return '<div style="color:#667;font-size:12px">No events yet.</div>'
    lines = []
    for entry in reversed(entries):
        kind = str(entry.get("kind", ""))
        stamp = str(entry.get("t", ""))[11:19]
        colour = _KIND_COLOURS.get(kind, "#455a64")
        lines.append(
            f'<div><span style="color:#889">{html.escape(stamp)}</span> '
            f'<b style="color:{colour}">{html.escape(kind)}</b> '
            f'{html.escape(str(entry.get("message", ""))[:160])}</div>'
        )
    return f'<div style="font-size:11px;line-height:1.35;font-family:monospace">{"".join(lines)}</div>'


#: The colour of each kind of observer, in the observers table and its rays (the 3-D view's camera and robot).
OBSERVER_COLOURS: dict[ObserverKind, str] = {ObserverKind.CAMERA: "#2870dc", ObserverKind.ROBOT: "#e67800"}


def observers_html(snap: Snapshot | None) -> str:
    """Every observer of ``snap`` as a table: its name and kind, heading σ, this cycle's bearing and its share of
    the fix's information as a bar (``Snapshot.observers``), and for a robot what it does (its leaf, its forward
    command, or why the separation guard stopped it)."""
    if snap is None or not snap.observers:
        return '<div style="font-size:12px;color:#667">No observers recorded in this snapshot.</div>'
    robots = {r.name: r for r in snap.robots}
    rows = []
    for o in snap.observers:
        colour = OBSERVER_COLOURS[o.kind]
        seen = "–" if o.bearing is None else f"{math.degrees(o.bearing):.1f}°"
        if o.share is None:
            share = '<span style="color:#889">no fix</span>'
        else:
            pct = 100.0 * o.share
            share = (f'<span style="display:inline-block;width:60px;height:8px;background:#e3e6ea;'
                     f'vertical-align:middle"><span style="display:block;height:8px;width:{pct:.0f}%;'
                     f'background:{colour}"></span></span> {pct:.0f}%')
        robot = robots.get(o.name)
        doing = ""
        if robot is not None:
            doing = (f"guard: {html.escape(robot.guarded)}" if robot.guarded
                     else f"{html.escape(robot.decision.leaf.value)} · {robot.command.v:+.2f} m/s")
        rows.append(
            f'<tr><td style="white-space:nowrap"><span style="color:{colour}">■</span> {html.escape(o.name)}</td>'
            f'<td style="color:#667">{html.escape(o.kind.value)}</td><td>{math.degrees(o.sigma):.2g}°</td>'
            f"<td>{seen}</td><td style=\"white-space:nowrap\">{share}</td>"
            f'<td style="color:#667;white-space:nowrap">{doing}</td></tr>'
        )
    head = ("<tr style=\"color:#667\"><th align=left>observer</th><th align=left>kind</th><th align=left>σ</th>"
            "<th align=left>bearing</th><th align=left>share of information</th><th align=left>leaf · v</th></tr>")
    return f'<table style="font-size:12px;border-spacing:6px 1px">{head}{"".join(rows)}</table>'
