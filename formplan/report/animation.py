"""The mission animation (GIF, and MP4 when ffmpeg is available), read from a simulation result.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from PIL import Image
from matplotlib.animation import FFMpegWriter, FuncAnimation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import LogNorm

from formplan.report.figures import _dose_norm, _graph_at, _quiet, draw_world


def animation(sim, frames: int = 100, fps: int = 12, figsize: tuple[float, float] = (6, 6)):
    """The run as a :class:`matplotlib.animation.FuncAnimation` (for ``to_jshtml()`` in a notebook).

    Shows robots, graph edges (the graph in effect: after a robot loss the recovered one), the target
    formation, the path, lost robots, live dose readings and the current source estimate. Returns
    ``(fig, anim)``; close ``fig`` when done.

    Parameters
    ----------
    sim:
        A :class:`~formplan.sim.SimulationResult`.
    frames:
        Number of frames, sampled evenly over the run.
    fps:
        Frames per second of playback.
    figsize:
        Figure size [inch].
    """
    fig, idx, draw, _ = _scene(sim, frames, figsize)
    anim = FuncAnimation(fig, draw, frames=idx, blit=False, interval=1000.0 / fps)
    return fig, anim


def _scene(sim, frames: int, figsize: tuple[float, float]):
    """The animation's figure: ``(fig, frame indices, draw(k), the artists draw(k) changes)``."""
    idx = np.unique(np.linspace(0, len(sim.t) - 1, max(2, frames)).astype(int))
    fig, ax = plt.subplots(figsize=figsize)
    xs, ys, dose = sim.dose_map
    ax.imshow(dose, extent=(xs[0], xs[-1], ys[0], ys[-1]), origin="lower", interpolation="nearest",
              norm=_dose_norm(dose), cmap="inferno", alpha=0.45, zorder=0)
    draw_world(ax, sim.world)
    # every frame is fully redrawn by the writer: no tick labels, their glyph rendering is a large share of each frame
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlabel("")
    ax.set_ylabel("")
    b = sim.world.bounds
    ax.set_title(f"{b[0, 1] - b[0, 0]:.0f} m x {b[1, 1] - b[1, 0]:.0f} m", fontsize=8)
    if len(sim.path):
        ax.plot(sim.path[:, 0], sim.path[:, 1], "--", color="tab:blue", lw=0.8, zorder=3)
    for s in sim.sources:
        ax.plot(*s, marker="*", color="yellow", ms=12, mec="k", zorder=8)
    edges = LineCollection([], colors="tab:cyan", lw=0.8, zorder=4)
    ax.add_collection(edges)
    tgt = ax.scatter([], [], s=25, facecolors="none", edgecolors="w", lw=0.8, zorder=5)
    peak_dose = float(np.max(sim.dose_rate, initial=0.0, where=~np.isnan(sim.dose_rate)))
    bots = ax.scatter([], [], s=18, c=[], cmap="viridis", norm=LogNorm(1e-2, max(peak_dose, 1e-1)), zorder=6)
    est, = ax.plot([], [], "x", color="cyan", ms=10, mew=2, zorder=9)
    txt = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8, color="k",
                  bbox=dict(fc="w", alpha=0.8, lw=0))
    w = max(1, int(round(1.0 / sim.settings.dt)))

    log = getattr(sim, "faults", None)
    lost_t = {e["robot"]: e["time_s"] for e in log.events if e["kind"] == "robot_lost"} if log is not None else {}
    lost_mark, = ax.plot([], [], "X", color="tab:red", ms=9, mec="k", zorder=9)

    def draw(k):
        p = sim.positions[k]
        e = _graph_at(sim, sim.t[k])
        edges.set_segments(np.stack([p[e[:, 0]], p[e[:, 1]]], axis=1))
        tgt.set_offsets(sim.targets[k])
        bots.set_offsets(p)
        with np.errstate(invalid="ignore"), _quiet():
            d = np.nanmean(sim.dose_rate[max(0, k - w):k + 1], axis=0)
        bots.set_array(np.maximum(np.nan_to_num(d, nan=1e-2), 1e-2))
        gone = [i for i, ti in lost_t.items() if ti <= sim.t[k]]
        lost_mark.set_data(p[gone, 0], p[gone, 1])
        line = (f"t = {sim.t[k]:6.1f} s   error {sim.error_max[k]:.2f} m   "
                f"max dose {np.nanmax(d, initial=0.0):.3g} µSv/h")
        if gone:
            line += f"\nlost: robot {', '.join(map(str, gone))}"
        j = np.searchsorted(sim.estimate_t, sim.t[k], side="right") - 1
        if j >= 0:
            e = sim.estimate_position[j]
            est.set_data([e[0]], [e[1]])
            err = sim.estimate_error[j]
            line += f"\nsource estimate ({e[0]:.1f}, {e[1]:.1f})" + (f", error {err:.2f} m" if np.isfinite(err) else "")
        txt.set_text(line)
        return edges, tgt, bots, est, txt, lost_mark

    return fig, idx, draw, (edges, tgt, bots, est, txt, lost_mark)


def _frames(fig, idx, draw, dynamic, dpi: float):
    """Each frame's RGB pixels ``(h, w, 3)``: the static scene (map, dose heat map, obstacles, path)
    drawn once, then per frame only the artists that move, over a copy of it (Agg blitting)."""
    canvas = FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    for a in dynamic:
        a.set_animated(True)     # left out of the full draw: the background holds the static scene only
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    for k in idx:
        canvas.restore_region(background)
        draw(k)
        for a in dynamic:
            fig.draw_artist(a)
        yield np.asarray(canvas.buffer_rgba())[..., :3].copy()


def write_animation(sim, out_dir: Path, frames: int = 100, fps: int = 12) -> list[Path]:
    """``animation.gif`` (and ``animation.mp4`` when imageio-ffmpeg is importable), see :func:`animation`.

    Parameters
    ----------
    sim:
        A :class:`~formplan.sim.SimulationResult`.
    out_dir:
        An existing directory.
    frames, fps:
        As for :func:`animation`.

    Returns
    -------
    list of Path
        The files written.
    """
    out_dir = Path(out_dir)
    fig, idx, draw, dynamic = _scene(sim, frames, (6, 6))
    files = [out_dir / "animation.gif"]
    # one palette per frame by fast octree quantisation (Pillow's adaptive default took ~50 ms a frame)
    images = [Image.fromarray(rgb).quantize(colors=255, method=Image.Quantize.FASTOCTREE)
              for rgb in _frames(fig, idx, draw, dynamic, dpi=70)]
    images[0].save(files[0], save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    plt.close(fig)
    if importlib.util.find_spec("imageio_ffmpeg") is not None:
        fig, anim = animation(sim, frames, fps)
        try:
            import imageio_ffmpeg  # here: an optional dependency (the 'video' extra), checked just above

            matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
            anim.save(out_dir / "animation.mp4", writer=FFMpegWriter(fps=fps), dpi=90)
            files.append(out_dir / "animation.mp4")
        except Exception:  # noqa: BLE001 -- MP4 is optional
            pass
        plt.close(fig)
    return files
