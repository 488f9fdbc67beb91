"""Pictures of samples, to check by eye that hands, grasps and contacts look right.

``python -m s2contact.data.show NAME --index I --out FILE.png [--split S] [--profile P] [--root R]``
(``--hand`` instead of NAME draws the synthetic hand itself).

Panels: the object and the hand coloured by contact (grey = lowest bin, then a heat scale, as in
ContactPose's figures) and the two together; for samples with frames also the image, the mask and
the initial hand estimate projected over the image (its silhouette outline and joints).
"""

from __future__ import annotations

import argparse
import io
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.backend_bases import FigureCanvasBase
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from s2contact.data.registry import build_dataset
from s2contact.data.sample import Sample
from s2contact.hand import build_hand_model
from s2contact.util.cli import parse_logged, refuse, refuses, writable_dir
from s2contact.util.io import write_bytes_atomic

_GREY = np.array([0.78, 0.78, 0.8])
# the hand, a perturbed or estimated input hand and the object, in every picture (bench.report.plots too)
HAND_COLOR, INPUT_COLOR, OBJECT_COLOR = np.array([0.95, 0.6, 0.35]), np.array([0.5, 0.85, 0.5]), np.array([0.55, 0.65, 0.85])
# printed at a page's text width, as bench.report.plots' figures, so that 7 pt type prints as 7 pt
WIDTH_IN, DPI = 6.9, 200
STYLE = {"font.size": 7, "axes.titlesize": 7, "figure.titlesize": 8, "legend.fontsize": 6, "xtick.labelsize": 6, "ytick.labelsize": 6}
_LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


log = logging.getLogger(__name__)


LOWEST_BIN = 0.1  # contact below this is ContactPose's lowest bin, drawn grey


def contact_colors(contact: np.ndarray, base: np.ndarray = _GREY) -> np.ndarray:
    """(V, 3) colours: grey in the lowest contact bin (< `LOWEST_BIN`), then a heat scale up to 1."""
    heat = plt.get_cmap("inferno_r")(0.15 + 0.85 * np.clip(contact, 0, 1))[:, :3]
    return np.where(contact[:, None] >= LOWEST_BIN, heat, base)


def contact_colormap() -> matplotlib.colors.ListedColormap:
    """`contact_colors` as a colormap over [0, 1], for colour bars."""
    return matplotlib.colors.ListedColormap(contact_colors(np.linspace(0, 1, 256)), name="contact")


def draw_mesh(ax, verts: np.ndarray, faces: np.ndarray, colors: np.ndarray, exact: np.ndarray | None = None) -> None:
    """Add a headlight-shaded mesh to 3-D axes; `colors` per vertex (V, 3) or one (3,); `exact` (V,)
    bool: a face all of whose vertices are exact keeps its colour unshaded (a colour bar reads it)."""
    tri = verts[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    shade = 0.35 + 0.65 * np.abs(n @ _LIGHT)
    if exact is not None:
        shade = np.where(exact[faces].all(1), 1.0, shade)
    face = colors[faces].mean(1) if colors.shape[0] == len(verts) else np.broadcast_to(colors, (len(faces), 3))
    ax.add_collection3d(Poly3DCollection(tri, facecolors=np.clip(face * shade[:, None], 0, 1), linewidths=0))


def draw_contact(ax, verts: np.ndarray, faces: np.ndarray, contact: np.ndarray | None) -> None:
    """A mesh coloured by its contact (V,) as `contact_colors`: the grey of the lowest bin shaded, to
    show the shape; the heat scale unshaded, so that it reads against `contact_colormap`'s colour bar.
    No contact: all grey."""
    if contact is None:
        draw_mesh(ax, verts, faces, _GREY)
    else:
        draw_mesh(ax, verts, faces, contact_colors(contact), exact=contact >= LOWEST_BIN)


def frame_axes(ax, points: np.ndarray, title: str) -> None:
    """Equal-aspect 3-D axes around `points`, no box, a title."""
    lo, hi = points.min(0), points.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=25, azim=-60)
    ax.set_axis_off()
    ax.set_title(title)


def _faces(sample: Sample) -> np.ndarray:
    model = sample.hand_params.model if sample.hand_params is not None else "synthetic"
    if model == "mano":
        return build_hand_model("mano").faces.numpy()
    return build_hand_model("synthetic", ncomps=None, flat_hand_mean=True).faces.numpy()


@plt.rc_context(STYLE)
def show_sample(sample: Sample, out: str | Path) -> Path:
    """Write a picture of `sample` to `out` (PNG)."""
    hand_verts = sample.hand_verts if sample.hand_verts is not None else sample.input_hand[0]
    hand_faces = _faces(sample)
    frames = sample.image is not None
    fig = plt.figure(figsize=(WIDTH_IN, 4.0 if frames else 2.6))
    cols = 3 if not frames else 4
    both = np.concatenate([hand_verts, sample.obj_verts])
    ax = fig.add_subplot(1 + frames, cols, 1, projection="3d")
    draw_contact(ax, sample.obj_verts, sample.obj_faces, sample.obj_contact)
    frame_axes(ax, sample.obj_verts, f"{sample.object_name}: object contact")
    ax = fig.add_subplot(1 + frames, cols, 2, projection="3d")
    draw_contact(ax, hand_verts, hand_faces, sample.hand_contact)
    frame_axes(ax, hand_verts, "hand contact")
    if sample.obj_contact is not None or sample.hand_contact is not None:
        bar = plt.cm.ScalarMappable(norm=matplotlib.colors.Normalize(0, 1), cmap=contact_colormap())
        fig.colorbar(bar, ax=ax, shrink=0.6, pad=0.0, label="contact")
    ax = fig.add_subplot(1 + frames, cols, 3, projection="3d")
    draw_mesh(ax, sample.obj_verts, sample.obj_faces, OBJECT_COLOR)
    draw_mesh(ax, hand_verts, hand_faces, HAND_COLOR)
    if sample.init_hand_verts is not None and not frames:
        draw_mesh(ax, sample.init_hand_verts, hand_faces, INPUT_COLOR)
    frame_axes(ax, both, "hand and object" + (" (green: perturbed input)" if sample.init_hand_verts is not None and not frames else ""))
    if frames:
        _image_panels(fig, sample, hand_faces, cols)
    return _save(fig, str(sample.meta.get("id", "")), out)


def _save(fig: plt.Figure, title: str, out: str | Path) -> Path:
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    buf = io.BytesIO()  # written whole or not at all: an interrupted picture never replaces the last one
    fig.savefig(buf, format=out.suffix[1:].lower() or "png", dpi=DPI)
    plt.close(fig)
    return write_bytes_atomic(out, buf.getvalue())


@plt.rc_context(STYLE)
def show_hand(out: str | Path) -> Path:
    """Picture of the synthetic hand: rest pose from the palm, back and side, and a closed grasp
    pose (`closing_pose` at curl 0.7), coloured by part."""
    import torch

    from s2contact.data.grasp import closing_pose
    from s2contact.hand.synthetic import PARTS

    hand = build_hand_model("synthetic", ncomps=None, flat_hand_mean=True)
    zero = torch.zeros(1, 3)
    curl = torch.full((1, 5), 0.7)
    style = {k: torch.tensor([v]) for k, v in (("spread", 0.3), ("ratio", 0.6), ("opposition", 0.7))}
    poses = {"rest": torch.zeros(1, 45), "closed": closing_pose(curl, **style)}
    palette = plt.get_cmap("tab10")(np.arange(len(PARTS)))[:, :3] * 0.5 + 0.45
    colors = palette[hand.parts.numpy()]
    faces = hand.faces.numpy()
    views = (("rest", 90, -90, "palm"), ("rest", -90, 90, "back"), ("rest", 0, 0, "side (thumb)"), ("closed", 20, -60, "closed"))
    fig = plt.figure(figsize=(WIDTH_IN, 2.1))
    for k, (pose, elev, azim, title) in enumerate(views):
        with torch.no_grad():
            v = hand(zero, poses[pose], torch.zeros(1, 10), zero).vertices[0].numpy()
        ax = fig.add_subplot(1, len(views), k + 1, projection="3d")
        draw_mesh(ax, v, faces, colors)
        frame_axes(ax, v, title)
        ax.view_init(elev=elev, azim=azim)
    return _save(fig, "synthetic hand: 778 vertices, 1538 faces, 16 joints + 5 tips; colours = parts " + ", ".join(PARTS), out)


def _project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    uv = points @ K.T
    return uv[:, :2] / uv[:, 2:3]


def _image_panels(fig, sample: Sample, hand_faces: np.ndarray, cols: int) -> None:
    ax = fig.add_subplot(2, cols, cols + 1)
    ax.imshow(sample.image)
    ax.set_title("image")
    ax = fig.add_subplot(2, cols, cols + 2)
    ax.imshow(sample.mask, cmap="viridis", vmin=0, vmax=2, interpolation="nearest")
    ax.set_title("mask (hand 1, object 2)")
    if sample.depth is not None:
        ax = fig.add_subplot(2, cols, cols + 3)
        ax.imshow(np.where(sample.depth > 0, sample.depth, np.nan), cmap="magma")
        ax.set_title("depth (m)")
    ax = fig.add_subplot(2, cols, cols + 4)
    ax.imshow(sample.image)
    K = sample.camera.K
    for verts, joints, color, label in (
        (sample.hand_verts, sample.hand_joints, "white", "truth"),
        (sample.init_hand_verts, sample.init_hand_joints, "lime", "initial estimate"),
    ):
        if verts is None:
            continue
        uv = _project(verts, K)
        ax.triplot(uv[:, 0], uv[:, 1], hand_faces, color=color, linewidth=0.15, alpha=0.5)
        j = _project(joints, K)
        ax.scatter(j[:, 0], j[:, 1], s=6, c=color, label=label)
    ax.set_xlim(0, sample.camera.width)
    ax.set_ylim(sample.camera.height, 0)
    ax.legend(loc="lower right")
    ax.set_title("hand: truth and initial estimate")


@refuses
def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m s2contact.data.show", description="Write a picture of one sample.")
    ap.add_argument("name", nargs="?", help="dataset name (see s2contact.data.list_datasets())")
    ap.add_argument("--hand", action="store_true", help="draw the synthetic hand itself instead of a sample")
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--split", default=None, help="default: the dataset's first split")
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--root", default=None, help="dataset folder (real datasets and grasp folders; a generated set: its cache folder)")
    ap.add_argument("--out", type=Path, required=True, help="the picture (.png, .pdf, .svg, ...)")
    args = parse_logged(ap, argv)
    if args.name is None and not args.hand:
        ap.error("give a dataset NAME or --hand")
    try:  # user errors in one line, before any work
        picture(args.out)
        if not args.hand:
            from s2contact.data.registry import get_dataset_spec

            split = args.split or get_dataset_spec(args.name).splits[0]
            ds = build_dataset(args.name, split, profile=args.profile, root=args.root)
            if not 0 <= args.index < len(ds):
                raise ValueError(f"--index {args.index} is outside {ds!r}: expected 0..{len(ds) - 1}")
            sample = ds[args.index]  # its files read and checked here
    except (ValueError, KeyError, FileNotFoundError) as err:
        refuse(ap, err, args.verbosity > 0)
    log.info("wrote %s", show_hand(args.out) if args.hand else show_sample(sample, args.out))


def picture(path: Path) -> Path:
    """`path` if a picture can be written there: a format matplotlib writes, a folder that can be written."""
    if path.is_dir():
        raise ValueError(f"--out {path} is a folder; give a file name such as {path / 'sample.png'}")
    formats = FigureCanvasBase.get_supported_filetypes()
    if path.suffix.lstrip(".").lower() not in formats:
        raise ValueError(f"--out {path}: not a picture format matplotlib writes; use one of {', '.join('.' + f for f in formats)}")
    writable_dir(path.parent)
    return path


if __name__ == "__main__":
    main()
