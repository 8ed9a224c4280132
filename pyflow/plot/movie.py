"""A movie of one task from its stored snapshots:
``python -m pyflow.plot movie STORE.h5 TASK -o flow.mp4|flow.gif [--color C] [--fps F]``.

Disks at their true diameters (copies across the periodic seam), coloured by
- speed: |r(t_k) - r(t_k-1)| / (t_k - t_k-1) over the free-flow speed f_ext / zeta
  (a fixed scale 0 to 2, so a colour means the same in every frame),
- d2min: log10 D2min between the frame and the one before (pyflow.analysis.d2min,
  r_cut the first minimum of g(r) of the first frame unless given; -5 to 0),
- neighbor-change: red where a neighbour changed since the frame before (rule of
  pyflow.analysis.neighbors), blue elsewhere;
the first frame takes the motion to the second.  Walls and obstacle drawn, the time
stamped.  Frames are read from the store a chunk at a time and handed to the encoder
one by one, so memory stays bounded whatever the length.  An .mp4 (or a .gif, when
ffmpeg is there) is encoded by ffmpeg (Debian's; tools/install.sh installs it); a
.gif without ffmpeg goes through Pillow, which keeps every frame (palette images, one
byte a pixel) until the end: it is refused beyond GIF_MEMORY bytes."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from .. import analysis, store
from ..analysis.rdf import neighbour_distance
from .draw import L_UNIT, T_UNIT, channel
from .errors import PlotError

__all__ = ["COLORS", "GIF_MEMORY", "movie", "frame_values"]

COLORS = ("speed", "d2min", "neighbor-change")
GIF_MEMORY = 2 * 1024**3
_CHUNK = 32


def frame_values(color, a, b, geo, params, r_cut, dr=0.2):
    """The colour values of frame b from the motion a -> b (a, b: (t, pos, image,
    image_y) of two frames)."""
    ta, ra, ia, iya = a
    tb, rb, ib, iyb = b
    kw = {"image0": ia, "image1": ib}
    if geo.periodic_y:
        kw.update(image0_y=iya, image1_y=iyb)
    if color == "speed":
        u = analysis.displacements(ra, rb, geo, **kw)
        return np.hypot(u[:, 0], u[:, 1]) / abs(tb - ta) / (abs(params.f_ext) / params.zeta)
    if color == "d2min":
        D = analysis.d2min(ra, rb, geo, r_cut, **kw)
        return np.log10(np.maximum(D, 1e-12))
    _, _, changed = analysis.neighbor_change(ra, rb, geo, r_cut, dr)
    return changed.astype(float)


class _Encoder:
    """Frames (RGBA bytes of w x h) to a movie file: piped to ffmpeg as raw video (an
    .mp4 with libx264; a .gif with a palette made from the first frame, so that
    ffmpeg holds no frames), or, without ffmpeg, a .gif through Pillow (every frame
    kept as a palette image until the end)."""

    def __init__(self, out: Path, fps: float, n_frames: int, size: tuple):
        self.out, self.fps, self.size = out, fps, size
        suffix = out.suffix.lower()
        if suffix not in (".mp4", ".gif"):
            raise PlotError(f"-o {out}: a movie must end in .mp4 or .gif")
        self.ffmpeg = shutil.which("ffmpeg")
        self.gif = suffix == ".gif"
        if self.ffmpeg is None:
            if not self.gif:
                raise PlotError("ffmpeg was not found: an .mp4 needs it (apt-get install "
                                "ffmpeg, which tools/install.sh runs as root); or write a "
                                ".gif (through Pillow)")
            need = n_frames * size[0] * size[1]
            if need > GIF_MEMORY:
                raise PlotError(f"a .gif of {n_frames} frames of {size[0]} x {size[1]} "
                                f"pixels through Pillow holds {need / 1024**3:.1f} GiB "
                                f"(limit {GIF_MEMORY / 1024**3:.0f} GiB) without ffmpeg: "
                                "install ffmpeg, or lower --dpi, or take every n-th frame "
                                "(--every)")
        self.name = "ffmpeg" if self.ffmpeg else "Pillow"
        self.proc, self.images, self.palette = None, [], None

    def _start(self, first: bytes):
        import subprocess
        import tempfile
        w, h = self.size
        raw = ["-f", "rawvideo", "-pix_fmt", "rgba", "-s", f"{w}x{h}", "-r", f"{self.fps:g}",
               "-i", "-"]
        cmd = [self.ffmpeg, "-y", "-loglevel", "error"] + raw
        if self.gif:
            self._tmp = tempfile.TemporaryDirectory()
            pal = Path(self._tmp.name) / "palette.png"
            subprocess.run([self.ffmpeg, "-y", "-loglevel", "error"] + raw +
                           ["-vf", "palettegen", str(pal)], input=first, check=True)
            cmd += ["-i", str(pal), "-lavfi", "paletteuse"]
        else:
            cmd += ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264",
                    "-pix_fmt", "yuv420p"]
        self.proc = subprocess.Popen(cmd + [str(self.out)], stdin=subprocess.PIPE)

    def add(self, rgba: bytes):
        if self.ffmpeg:
            if self.proc is None:
                self._start(rgba)
            self.proc.stdin.write(rgba)
            return
        from PIL import Image
        img = Image.frombuffer("RGBA", self.size, rgba, "raw", "RGBA", 0, 1).convert("RGB")
        if self.palette is None:
            self.palette = img.quantize(256)
        self.images.append(img.quantize(palette=self.palette))

    def close(self):
        if self.ffmpeg:
            if self.proc is not None:
                self.proc.stdin.close()
                if self.proc.wait() != 0:
                    raise PlotError(f"ffmpeg failed writing {self.out} (exit "
                                    f"{self.proc.returncode})")
            return
        ms = int(round(1000 / self.fps))
        self.images[0].save(self.out, save_all=True, append_images=self.images[1:],
                            duration=ms, loop=0)
        self.images = []


def _frames(rec, every):
    """(t, positions, image, image_y) of every `every`-th snapshot, streamed."""
    k = 0
    for ch in rec.snapshot_chunks(chunk=_CHUNK):
        for i in range(len(ch)):
            if k % every == 0:
                yield (float(ch.t[i]), ch.positions[i], ch.image[i], ch.image_y[i])
            k += 1


def _check(color, fps, every, dpi) -> None:
    if color not in COLORS:
        raise PlotError(f"--color {color!r}: one of {', '.join(COLORS)}")
    if not (isinstance(fps, (int, float)) and 1 <= fps <= 120):
        raise PlotError(f"--fps {fps!r}: allowed range 1 to 120")
    if not (isinstance(every, int) and every >= 1):
        raise PlotError(f"--every {every!r}: allowed range integer >= 1")
    if not (isinstance(dpi, (int, float)) and 20 <= dpi <= 600):
        raise PlotError(f"--dpi {dpi!r}: allowed range 20 to 600")


class _Scene:
    """The figure drawn once (axes, labels, boundaries, colour bar) and each frame's
    disks and time stamp drawn over its saved background (blitting)."""

    def __init__(self, geo, d, color: str, dpi: float, label: str):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import EllipseCollection
        from matplotlib.figure import Figure
        self.L_x, L_y = geo.box
        self.color, self.label = color, label
        fig = Figure(figsize=(8.0, max(2.2, 8.0 * L_y / self.L_x + 0.9)), dpi=dpi)
        self.ax = fig.add_axes((0.07, 0.12, 0.82, 0.76))
        channel(self.ax, geo)
        # every disk and its copies one period to each side: a collection of fixed size
        # whose offsets move (the axes clip the copies outside the box)
        n = len(d)
        self.coll = EllipseCollection(np.tile(d, 3), np.tile(d, 3), np.zeros(3 * n),
                                      units="xy", offsets=np.zeros((3 * n, 2)),
                                      offset_transform=self.ax.transData, linewidths=0.15,
                                      edgecolors="k")
        if color == "neighbor-change":
            from matplotlib.colors import ListedColormap
            self.coll.set_cmap(ListedColormap(["#1f77b4", "#d62728"]))
            self.coll.set_clim(0, 1)
        else:
            self.coll.set_cmap("viridis" if color == "speed" else "magma")
            self.coll.set_clim(*((0.0, 2.0) if color == "speed" else (-5.0, 0.0)))
            cax = fig.add_axes((0.91, 0.12, 0.015, 0.76))
            fig.colorbar(self.coll, cax=cax).set_label(
                r"$|v| \zeta / f_{\rm ext}$" if color == "speed"
                else r"$\log_{10} D^2_{\rm min}$ [$\bar\sigma^2$]")
        self.ax.add_collection(self.coll)
        self.stamp = self.ax.set_title("", fontsize=9)
        self.canvas = FigureCanvasAgg(fig)
        self.coll.set_animated(True)
        self.stamp.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)
        self.size = self.canvas.get_width_height()

    def frame(self, frame, values) -> bytes:
        """The RGBA bytes of one frame coloured by values."""
        t, pos, _, _ = frame
        x = np.mod(pos[:, 0], self.L_x)
        self.coll.set_offsets(np.concatenate(
            [np.column_stack([x + s, pos[:, 1]]) for s in (0.0, self.L_x, -self.L_x)]))
        self.coll.set_array(np.tile(values, 3))
        self.stamp.set_text(f"{self.label}: t = {t:g} {T_UNIT}, colour: {self.color}; "
                            f"lengths {L_UNIT}")
        self.canvas.restore_region(self.background)
        self.ax.draw_artist(self.coll)
        self.ax.draw_artist(self.stamp)
        return bytes(self.canvas.buffer_rgba())


def _open_task(store_path, task: str, every: int):
    """(open Ensemble, record, frame count), refusing a task without 2 frames."""
    try:
        ens = store.open(store_path)
    except (OSError, store.StoreError) as exc:
        raise PlotError(f"cannot read {store_path}: {exc}") from None
    if task not in ens:
        ens.close()
        raise PlotError(f"task {task!r} is not in {ens.path} (it has {len(ens)} tasks, "
                        f"e.g. {ens.task_ids[:3]})")
    rec = ens[task]
    n_snap = len(rec.snapshot_times)
    n_frames = (n_snap + every - 1) // every
    if n_frames < 2:
        ens.close()
        raise PlotError(f"task {task} has {n_snap} snapshots: a movie needs 2 frames or "
                        "more (set [run] snapshot_every, or a smaller --every)")
    return ens, rec, n_frames


def movie(store_path, task: str, out, color: str = "speed", fps: float = 25.0,
          dpi: float = 100.0, every: int = 1, r_cut: float | None = None, dr: float = 0.2,
          progress: bool = True) -> dict:
    """Write the movie of `task` to `out` (see the module docstring); returns
    {'frames', 'fps', 'duration', 'encoder', 'path'}."""
    from tqdm import tqdm
    out = Path(out)
    _check(color, fps, every, dpi)
    ens, rec, n_frames = _open_task(store_path, task, every)
    with ens:
        geo, p = rec.geometry, rec.params
        scene = _Scene(geo, rec.final.diameters, color, dpi, task)
        enc = _Encoder(out, fps, n_frames, scene.size)
        bar = tqdm(total=n_frames, unit="frame", disable=not progress, desc=out.name)
        written, first, prev = 0, None, None
        try:
            for fr in _frames(rec, every):
                if first is None:              # drawn with the motion to the second
                    first = fr
                    if r_cut is None and color != "speed":
                        r_cut = float(neighbour_distance(fr[1], geo))
                    prev = fr
                    continue
                v = frame_values(color, prev, fr, geo, p, r_cut, dr)
                for f in ((first, fr) if written == 0 else (fr,)):
                    enc.add(scene.frame(f, v))
                    written += 1
                    bar.update(1)
                prev = fr
        finally:
            bar.close()
            enc.close()
    return {"frames": written, "fps": float(fps), "duration": written / float(fps),
            "encoder": enc.name, "path": out}
