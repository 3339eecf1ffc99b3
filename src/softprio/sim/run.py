"""``softprio execute``: a run's learned controller and its trajectory replay, executed in MuJoCo, written out.

``DIR`` receives ``execution.json`` (see :func:`execute_run`), one figure per task (``execution_<task>.png``: the
task point's error over time and its path, kinematic beside executed), ``report.html`` (the same as a page) and,
where MuJoCo can render offscreen (``MUJOCO_GL=egl`` or ``osmesa``), ``motion.gif`` of the closed-loop execution
(pushed, when there is a push). The run's own ``report.html``, if it has one, gains an "Execution in MuJoCo" section
(replaced on every execution). The folder is written as one consistent set (:mod:`softprio.outputs`).
"""

from __future__ import annotations

import base64
import html
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.errors import ConfigError
from softprio.runs.folder import REPORT_FILE

Array = NDArray[np.float64]
Say = Callable[[str], None]

SECTION_START = "<!-- softprio:execution -->"
SECTION_END = "<!-- /softprio:execution -->"
#: Video: frames per second, size [px], and the longest motion it shows at that rate [s].
VIDEO_FPS = 20
VIDEO_SIZE = (320, 400)
INSTALL_HINT = "MuJoCo is not installed: pip install 'softprio[sim]'"


def mujoco_version() -> str:
    """The installed MuJoCo's version, or a ConfigError saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise ConfigError(INSTALL_HINT) from None
    except (RuntimeError, OSError) as exc:  # e.g. MUJOCO_GL set to a value MuJoCo does not know
        raise ConfigError(f"MuJoCo cannot start: {exc} (MUJOCO_GL: egl, osmesa or glfw)") from None
    return str(mujoco.__version__)


def execute_run(run_dir: str | Path, out_dir: str | Path, push: str | None = None, video: bool = True,
                say: Say | None = None) -> dict[str, Any]:
    """Execute the run in ``run_dir`` in MuJoCo (closed loop, open loop, and both pushed with ``push``, a
    :func:`~softprio.sim.execute.parse_push` string); write the outputs to ``out_dir``; return ``execution.json``::

        {"simulator": "mujoco", "mujoco_version": str, "scenario": str, "run": str,
         "model": {"mass_source", "masses", "servo_kv", "torque_limits", "physics_dt", "servo_time_constant"},
         "kinematic": E, "closed_loop": E, "open_loop": E, "push": {"force", ..., "closed_loop": E, "open_loop": E}
         | null, "video": "motion.gif" | null, "video_note": why there is no video (null when there is one, or none was
         asked for), "files": [...]}

    with every E ``{"errors": {task: m}, "constraints": [{"name", "value", "satisfied"}], "cost",
    "final_distance": {task: m}, "peak_torque": [N m], "torque_saturated": fraction of physics steps with an actuator
    at its limit}`` (the kinematic one without torques). The open loop sends trajectory.npz's ``qdot``; a simulation
    that becomes unstable (MuJoCo resets it after non-finite accelerations) is an error, not a result.
    """
    from softprio.deploy import LearnedController
    from softprio.outputs import json_text, prepare_output, staged, state_of
    from softprio.runs.folder import load_run, stored_velocities
    from softprio.sim.execute import closed_loop_command, open_loop_command, parse_push, score, simulate
    from softprio.sim.model import PHYSICS_DT, SERVO_TIME_CONSTANT, build_sim_model

    tell: Say = say if say is not None else (lambda _m: None)
    version = mujoco_version()
    run = Path(run_dir)
    problem, params, _ = load_run(run)
    run_state = state_of(run)
    stored = stored_velocities(run, problem)
    the_push = (parse_push(push, problem.robot.point_names, problem.plan.horizon) if push is not None else None)
    _check_apart(Path(out_dir), run)
    target = prepare_output(out_dir, "execution")
    t0 = time.perf_counter()
    plan = problem.plan
    ctrl = LearnedController.from_problem(problem, params)
    sm = build_sim_model(problem.robot, problem.q0)
    kinematic = plan.run(params)
    tell("simulating: closed loop")
    runs: dict[str, Any] = {}
    runs["closed_loop"] = simulate(sm, problem.q0, plan.dt, plan.n_steps, closed_loop_command(ctrl))
    tell("simulating: open loop")
    runs["open_loop"] = simulate(sm, problem.q0, plan.dt, plan.n_steps, open_loop_command(stored))
    if the_push is not None:
        tell("simulating: pushed")
        runs["push_closed_loop"] = simulate(sm, problem.q0, plan.dt, plan.n_steps, closed_loop_command(ctrl),
                                            the_push)
        runs["push_open_loop"] = simulate(sm, problem.q0, plan.dt, plan.n_steps, open_loop_command(stored),
                                          the_push)

    def scored(key: str) -> dict[str, Any]:
        return {**score(problem, runs[key].q), "peak_torque": [float(v) for v in runs[key].torque],
                "torque_saturated": float(runs[key].saturated)}

    doc: dict[str, Any] = {
        "simulator": "mujoco",
        "mujoco_version": version,
        "scenario": problem.scenario.name,
        "run": str(run.resolve()),
        "model": {"mass_source": sm.mass_source, "masses": [float(m) for m in sm.masses],
                  "servo_kv": [float(k) for k in sm.kv], "torque_limits": [float(v) for v in sm.torque_limits],
                  "physics_dt": float(sm.model.opt.timestep), "physics_dt_max": PHYSICS_DT,
                  "servo_time_constant": SERVO_TIME_CONSTANT, "joint_names": list(problem.robot.joint_names)},
        "kinematic": score(problem, kinematic.q),
        "closed_loop": scored("closed_loop"),
        "open_loop": scored("open_loop"),
        "push": None if the_push is None else {**the_push.describe(), "closed_loop": scored("push_closed_loop"),
                                               "open_loop": scored("push_open_loop")},
    }
    with staged(target) as staging:
        stage = staging.path
        tell("figures")
        figures = _write_figures(stage, problem, kinematic.q, runs, the_push)
        if video:
            tell("video")
        shown = runs.get("push_closed_loop", runs["closed_loop"])
        label = "closed loop, pushed" if the_push is not None else "closed loop"
        paths = {n: plan.references[i] for i, n in enumerate(problem.task_names)}  # position tasks (see above)
        note = (_write_video(stage / "motion.gif", sm, shown.frames, sm.model.opt.timestep, label=label,
                             paths=paths, push=the_push) if video else None)
        doc["video"] = "motion.gif" if video and note is None else None
        doc["video_note"] = note
        section = execution_section(doc, {f: (stage / f).read_bytes() for f in figures})
        (stage / "report.html").write_text(_page(doc, section), encoding="utf-8")
        doc["seconds"] = float(time.perf_counter() - t0)
        doc["written_by"] = "softprio"
        files = sorted(p.name for p in stage.iterdir() if p.is_file())
        doc["files"] = [*files, "execution.json"]
        (stage / "execution.json").write_text(json_text(doc), encoding="utf-8")
        staging.commit()
    if (run / REPORT_FILE).is_file():
        _insert_section(run, section, run_state, tell)
    return doc


def _check_apart(out: Path, run: Path) -> None:
    """An execution's folder is neither the run's folder, nor inside it, nor around it."""
    try:
        o, r = Path(os.path.abspath(out.resolve())), Path(os.path.abspath(run.resolve()))
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise ConfigError(f"--out {str(out)!r}: {exc}") from None
    if o == r:
        raise ConfigError(f"--out {str(out)!r} is the run folder itself; give another folder")
    if r in o.parents:
        raise ConfigError(f"--out {str(out)!r} is inside the run folder; give a folder outside it")
    if o in r.parents:
        raise ConfigError(f"--out {str(out)!r} holds the run folder; give a folder of its own")


def _write_figures(stage: Path, problem: Any, kin_q: Array, runs: dict[str, Any], push: Any) -> list[str]:
    from matplotlib.figure import Figure

    from softprio.report.figures import figure_filename

    plan = problem.plan
    times = plan.times
    styles = {"closed_loop": ("closed loop", "tab:green", "-"), "open_loop": ("open loop", "tab:orange", "-"),
              "push_closed_loop": ("pushed, closed loop", "tab:green", "--"),
              "push_open_loop": ("pushed, open loop", "tab:orange", "--")}
    names = []
    scored = {key: plan.trajectory_errors(q) for key, q in [("kinematic", kin_q), *[(k, r.q) for k, r in runs.items()]]}
    for i, task in enumerate(plan.tasks):
        if not task.point:  # a posture: its joint distance only
            continue
        fig = Figure(figsize=(10.0, 4.0), layout="constrained")
        ax_e = fig.add_subplot(1, 2, 1)
        ax_p = fig.add_subplot(1, 2, 2, projection="3d")
        ref = plan.references[i]
        ax_p.plot(ref[:, 0], ref[:, 1], ref[:, 2], color="red", lw=1, label="reference")
        for key, (points, errors, _) in scored.items():
            x = points[i]
            label, color, ls = styles.get(key, ("kinematic", "black", ":"))
            ax_e.plot(times, 1000 * errors[:, i], color=color, ls=ls, label=label)
            ax_p.plot(x[:, 0], x[:, 1], x[:, 2], color=color, ls=ls, label=label)
        if push is not None:
            ax_e.axvspan(push.start, min(push.start + push.duration, float(times[-1])), color="0.85", zorder=0,
                         label=f"push on {push.point}")
        ax_e.set_xlabel("t [s]")
        ax_e.set_ylabel("angle to the reference [mrad]" if plan.kinds[i] == 1 else "distance to the reference [mm]")
        ax_e.set_title(f"{task.name}: error, kinematic and executed")
        ax_e.legend(fontsize=8)
        ax_p.set_title(f"{task.name}: path [m]")
        ax_p.set_xlabel("x", labelpad=8)
        ax_p.set_ylabel("y", labelpad=8)
        ax_p.set_zlabel("z", labelpad=8)
        ax_p.tick_params(labelsize=7)
        # equal scales on the three axes, so the path's shape is true
        pts = np.concatenate([ref, *[problem.robot.positions(task.point, r.q) for r in runs.values()]])
        mid, half = 0.5 * (pts.max(axis=0) + pts.min(axis=0)), 0.5 * float(np.ptp(pts, axis=0).max()) + 1e-3
        ax_p.set_xlim(mid[0] - half, mid[0] + half)
        ax_p.set_ylim(mid[1] - half, mid[1] + half)
        ax_p.set_zlim(mid[2] - half, mid[2] + half)
        ax_p.legend(fontsize=7, loc="upper left")
        name = figure_filename("execution", task.name)
        fig.savefig(stage / name, dpi=110)
        names.append(name)
    return names


def _write_video(path: Path, sm: Any, frames: Array, timestep: float, label: str = "",
                 paths: dict[str, Array] | None = None, push: Any = None) -> str | None:
    """``motion.gif`` of the joint trajectory ``frames`` (one row per physics step); None when written, else why
    not (offscreen rendering unavailable).

    Each frame shows which run it is (``label``) and the time; the tasks' reference ``paths`` (name → (N+1, 3) [m])
    as red polylines (named in a legend); while ``push`` acts, a magenta arrow at its point along the force (length
    1 cm per N, at most 25 cm) and the force in the legend.
    """
    import warnings

    import mujoco
    from PIL import Image, ImageDraw

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # GLFW's own warnings when there is no display
            renderer = mujoco.Renderer(sm.model, VIDEO_SIZE[0], VIDEO_SIZE[1])
    except Exception as exc:  # no OpenGL context: MuJoCo raises several kinds here
        return (f"no video: MuJoCo cannot render offscreen here ({type(exc).__name__}: {str(exc).splitlines()[0]}); "
                "set MUJOCO_GL=egl or MUJOCO_GL=osmesa with its library installed")
    try:
        data = mujoco.MjData(sm.model)
        cam = mujoco.MjvCamera()
        data.qpos[sm.qpos] = frames[0]
        mujoco.mj_forward(sm.model, data)
        pts = np.array([data.xpos[b] for b in range(1, sm.model.nbody)])
        cam.lookat[:] = pts.mean(axis=0)
        cam.distance = max(0.5, 3.0 * float(np.max(np.linalg.norm(pts - pts.mean(axis=0), axis=1))))
        cam.azimuth, cam.elevation = 135.0, -20.0
        every = max(1, round(1.0 / (VIDEO_FPS * timestep)))
        images = []
        for i in range(0, frames.shape[0], every):
            t = i * timestep
            data.qpos[sm.qpos] = frames[i]
            mujoco.mj_forward(sm.model, data)
            renderer.update_scene(data, camera=cam)
            for ref in (paths or {}).values():
                step = max(1, ref.shape[0] // 60)
                for a, b in zip(ref[:-step:step], ref[step::step], strict=True):
                    _add_connector(renderer.scene, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.005, a, b, (1.0, 0.1, 0.1, 1.0))
            acting = push is not None and push.active(t)
            if acting:
                tip = np.asarray(data.site_xpos[sm.sites[push.point]], dtype=float)
                force = np.asarray(push.force, dtype=float)
                length = min(0.25, 0.01 * float(np.linalg.norm(force)))
                tail = tip - length * force / max(float(np.linalg.norm(force)), 1e-12)
                _add_connector(renderer.scene, mujoco.mjtGeom.mjGEOM_ARROW, 0.012, tail, tip, (0.9, 0.0, 0.9, 1.0))
            image = Image.fromarray(renderer.render())
            draw = ImageDraw.Draw(image)
            caption = f"{label}   t = {t:.2f} s" if label else f"t = {t:.2f} s"
            draw.rectangle((0, 0, image.width, 14), fill=(255, 255, 255))
            draw.text((4, 2), caption, fill=(0, 0, 0))
            draw.rectangle((0, image.height - 14, image.width, image.height), fill=(255, 255, 255))
            draw.text((4, image.height - 12), "red: references", fill=(200, 0, 0))
            if acting:
                draw.text((120, image.height - 12), f"magenta: push {float(np.linalg.norm(push.force)):.0f} N on "
                          f"{push.point}", fill=(160, 0, 160))
            images.append(image)
        # One palette for every frame, from a few of them side by side (a palette per frame would merge the red
        # references into the magenta push, or shift colours between frames).
        picks = sorted({0, len(images) // 3, len(images) // 2, 2 * len(images) // 3, len(images) - 1})
        mosaic = Image.new("RGB", (images[0].width * len(picks), images[0].height))
        for j, k in enumerate(picks):
            mosaic.paste(images[k], (j * images[0].width, 0))
        scene_colours = mosaic.quantize(colors=256 - len(_OVERLAY_COLOURS), method=Image.Quantize.MEDIANCUT)
        entries = (scene_colours.getpalette() or [])[: 3 * (256 - len(_OVERLAY_COLOURS))]
        entries += [c for rgb in _OVERLAY_COLOURS for c in rgb]  # the overlays keep their own colours
        palette = Image.new("P", (1, 1))
        palette.putpalette(entries + [0] * (768 - len(entries)))
        frames_p = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
        frames_p[0].save(path, save_all=True, append_images=frames_p[1:], duration=round(1000 / VIDEO_FPS), loop=0)
    finally:
        renderer.close()
    return None


#: Palette entries kept for the video's overlays: shades of the references' red and the push's magenta, text.
_OVERLAY_COLOURS = ((255, 26, 26), (210, 20, 20), (160, 15, 15), (110, 10, 10), (230, 0, 230), (160, 0, 160),
                    (110, 0, 110), (200, 0, 0), (0, 0, 0), (255, 255, 255))


def _add_connector(scene: Any, kind: Any, width: float, a: Array, b: Array, rgba: tuple[float, ...]) -> None:
    """Append a decorative geom from ``a`` to ``b`` [m] to a MuJoCo scene (nothing when the scene is full)."""
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, kind, np.zeros(3), np.zeros(3), np.zeros(9), np.asarray(rgba, dtype=np.float32))
    mujoco.mjv_connector(geom, kind, width, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    scene.ngeom += 1


def _cell(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def execution_section(doc: dict[str, Any], figures: dict[str, bytes]) -> str:
    """The "Execution in MuJoCo" HTML section: errors and constraints of every execution, and the figures."""
    rows = [("kinematic (rollout)", doc["kinematic"]), ("closed loop", doc["closed_loop"]),
            ("open loop (trajectory.npz)", doc["open_loop"])]
    if doc["push"] is not None:
        rows += [("pushed, closed loop", doc["push"]["closed_loop"]), ("pushed, open loop", doc["push"]["open_loop"])]
    tasks = list(doc["kinematic"]["errors"])
    cons = [c["name"] for c in doc["kinematic"]["constraints"]]
    head = ["execution", *[f"{t} error [m]" for t in tasks], *[f"{t} final [mm]" for t in tasks], "cost",
            *[f"{c} holds" for c in cons], "at torque limit [%]"]
    body = []
    for label, e in rows:
        cells = [label, *[e["errors"][t] for t in tasks], *[1000 * e["final_distance"][t] for t in tasks], e["cost"],
                 *[c["satisfied"] for c in e["constraints"]],
                 100 * e["torque_saturated"] if "torque_saturated" in e else "-"]
        body.append("<tr>" + "".join(f"<td>{_cell(c)}</td>" for c in cells) + "</tr>")
    table = ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>" + "".join(body)
             + "</table>")
    push = doc["push"]
    push_text = "" if push is None else (
        f"<p>Push: {html.escape(str(push['force']))} N on {html.escape(push['point'])} from {push['start']:g} s for "
        f"{push['duration']:g} s.</p>")
    model = doc["model"]
    imgs = "".join(f'<img alt="{html.escape(n)}" style="max-width:100%" src="data:image/png;base64,'
                   f'{base64.b64encode(b).decode()}">' for n, b in figures.items())
    note = "" if doc.get("video_note") is None else f"<p class=\"muted\">{html.escape(doc['video_note'])}</p>"
    return (f'{SECTION_START}<section id="execution"><h2>Execution in MuJoCo {html.escape(doc["mujoco_version"])}'
            f"</h2><p>Physics at {1000 * model['physics_dt']:.3g} ms, joint velocity servos (time constant "
            f"{1000 * model['servo_time_constant']:g} ms) with gravity compensation; masses: {model['mass_source']}. "
            f"Closed loop: the learned controller on the simulated joints; open loop: the stored joint velocities."
            f"</p>{push_text}{table}{imgs}{note}</section>{SECTION_END}")


def _page(doc: dict[str, Any], section: str) -> str:
    gif = '<p><img alt="motion" src="motion.gif"></p>' if doc.get("video") else ""
    title = f"softprio execution: {doc['scenario']}"
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
            "<style>body{font-family:sans-serif;margin:2em;max-width:1200px}table{border-collapse:collapse}"
            "td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}.muted{color:#777}</style></head><body>"
            f"<h1>{html.escape(title)}</h1>{gif}{section}</body></html>\n")


def _insert_section(run: Path, section: str, state: str, tell: Say) -> None:
    """Put ``section`` into the run's report.html, replacing an earlier one: the run folder is written again whole
    (:func:`softprio.outputs.rewrite`), and only if it is still the run that was executed."""
    from softprio.errors import OutputError
    from softprio.outputs import rewrite

    try:
        text = (run / REPORT_FILE).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        tell("the run's report.html is not readable UTF-8: the execution section was not added to it")
        return
    start, end = text.find(SECTION_START), text.find(SECTION_END)
    if start >= 0 and end > start:
        text = text[:start] + section + text[end + len(SECTION_END):]
    elif "</body>" in text:
        cut = text.rindex("</body>")
        text = text[:cut] + section + "\n" + text[cut:]
    else:
        return
    try:
        rewrite(run, "run", {REPORT_FILE: text}, expect=state)
    except OutputError as exc:
        tell(f"the run's report.html was not updated: {exc}")
