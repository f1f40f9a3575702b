#!/usr/bin/env python3
"""Derive the course track from the simulator screenshot (the spec's Figure 7).

    python scripts/derive_track.py [SCREENSHOT]

Writes apds_ros2/data/course_track.yaml and docs/track-overlay.png; deterministic, so a rerun
regenerates both byte-identically. Method (docs/track.md has the numbers):

1. Segment the road: every pixel is explained as a blend ``white - a * (white - road grey)``;
   a pixel is road where the blend fits (in brightness and in the road's slight blue tint, so
   the neutral-grey text and buttons drop out) with coverage a >= 0.5. Pixels no blend explains
   (icons, roofs, wheels, labels) are "occluded", dilated a little; the road under them is
   unknown and gets filled by interpolating the centreline across them.
2. Centreline: an initial guess from per-angle radial midpoints around the road's centroid,
   then a few rounds of moving each point to the midpoint between the road edges found along
   its normal (half-coverage crossings, sub-pixel). Occluded or inconsistent samples (the icons,
   the junction notch near house 3) are interpolated periodically from their neighbours; the
   loop is then smoothed with a periodic Gaussian and resampled uniformly. The road width is
   the median edge-to-edge distance of the valid normal samples.
3. Pixel -> feet: ft = s * px + (ox, oy), one uniform scale, fitted by least squares to the
   four labelled points against where each icon sits on the road: the centreline point nearest
   the icon's centre (the car body, the house squares). Icon centres are reported too.
4. The centreline in feet is resampled to about 1-ft spacing, counter-clockwise on screen,
   starting at the pickup's stop point.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import deque
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from apds_ros2.track.geometry import Track, build_track  # noqa: E402

DEFAULT_IMAGE = ROOT / 'docs' / 'figures' / 'fig7-simulator-route.png'   # the spec's Figure 7
TRACK_OUT = ROOT / 'apds_ros2' / 'data' / 'course_track.yaml'
OVERLAY_OUT = ROOT / 'docs' / 'track-overlay.png'

# The labelled points of Figure 7, feet, screen frame (origin top-left, y down).
PICKUP_FT = (52.5, 267.5)
HOUSES_FT = {1: (575.0, 265.0), 2: (313.0, 443.0), 3: (290.0, 115.0)}
START_HEADING = math.pi / 2

WHITE = 255.0
ROAD_RGB = np.array([159.0, 167.0, 171.0])     # the road's flat fill colour
# Icon fill colours and how to tell them (RGB, tolerance).
ICONS = {
    'pickup': ((231.0, 63.0, 13.0), 40.0),     # the red car
    'house1': ((255.0, 231.0, 79.0), 25.0),    # yellow
    'house2': ((156.0, 197.0, 64.0), 25.0),    # green
    'house3': ((85.0, 192.0, 235.0), 25.0),    # blue
}

BLEND_TOL = 12.0        # max channel error of the white/road blend model, grey levels
TINT_TOL = 0.35         # max disagreement of coverage from brightness vs from blue tint
OCCLUDED_GROW = 2       # px the occluded mask is grown by
RADIAL_ANGLES = 720
NORMAL_REACH = 24.0     # px searched either side of the centreline for the road edges
REFINE_ROUNDS = 4
STEP_PX = 1.0           # centreline spacing while refining, px
SMOOTH_SIGMA_PX = 5.0   # periodic Gaussian smoothing of the centreline, px
SPACING_FT = 1.0


# --- image ---------------------------------------------------------------------------------
def load_rgb(path: Path) -> np.ndarray:
    """The screenshot as an (H, W, 3) float array."""
    with Image.open(path) as im:
        return np.asarray(im.convert('RGB'), dtype=float)


def dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """Binary dilation by a disc (numpy shifts)."""
    out = mask.copy()
    h, w = mask.shape
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if dx * dx + dy * dy > radius * radius or (dx == 0 and dy == 0):
                continue
            src = mask[max(0, -dy):h - max(0, dy), max(0, -dx):w - max(0, dx)]
            out[max(0, dy):h - max(0, -dy), max(0, dx):w - max(0, -dx)] |= src
    return out


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of a boolean mask."""
    h, w = mask.shape
    label = np.zeros(mask.shape, dtype=np.int32)
    flat = mask.ravel()
    lab = label.ravel()
    best, best_size, current = 0, 0, 0
    for start in np.flatnonzero(flat):
        if lab[start]:
            continue
        current += 1
        lab[start] = current
        queue, size = deque([int(start)]), 0
        while queue:
            i = queue.popleft()
            size += 1
            y, x = divmod(i, w)
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    yy, xx = y + dy, x + dx
                    if 0 <= yy < h and 0 <= xx < w:
                        j = yy * w + xx
                        if flat[j] and not lab[j]:
                            lab[j] = current
                            queue.append(j)
        if size > best_size:
            best, best_size = current, size
    return label == best


def segment_road(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(road coverage in [0, 1] with NaN where occluded, occluded mask)."""
    depth = WHITE - ROAD_RGB
    cover = np.clip(((WHITE - rgb) @ depth) / float(depth @ depth), 0.0, 1.0)
    model = WHITE - cover[..., None] * depth
    fits = np.abs(rgb - model).max(axis=-1) <= BLEND_TOL
    tint = (rgb[..., 2] - rgb[..., 0]) / (ROAD_RGB[2] - ROAD_RGB[0])
    fits &= np.abs(tint - cover) <= TINT_TOL
    occluded = dilate(~fits, OCCLUDED_GROW)
    road = (cover >= 0.5) & ~occluded
    # Keep the road loop (bridged by the icons sitting on it), drop stray road-coloured bits.
    keep = largest_component(road | occluded) & road
    cover = np.where(keep | (cover < 0.5), cover, 0.0)
    cover = np.where(occluded, np.nan, cover)
    return cover, occluded


def sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a 2-D array at pixel-centre coordinates; NaN propagates, 0 outside."""
    h, w = img.shape
    x0 = np.floor(x).astype(int)
    y0 = np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    out = np.zeros(np.broadcast(x, y).shape)
    inside = (x0 >= 0) & (y0 >= 0) & (x0 < w - 1) & (y0 < h - 1)
    xi, yi, fxi, fyi = x0[inside], y0[inside], fx[inside], fy[inside]
    out[inside] = (img[yi, xi] * (1 - fxi) * (1 - fyi) + img[yi, xi + 1] * fxi * (1 - fyi)
                   + img[yi + 1, xi] * (1 - fxi) * fyi + img[yi + 1, xi + 1] * fxi * fyi)
    return out


# --- centreline ----------------------------------------------------------------------------
def fill_periodic(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Linear interpolation of the invalid entries of a periodic sequence."""
    n = len(values)
    idx = np.flatnonzero(valid)
    if len(idx) == 0:
        raise RuntimeError('no valid samples to interpolate from')
    xp = np.concatenate([idx - n, idx, idx + n])
    fp = np.concatenate([values[idx]] * 3)
    return np.interp(np.arange(n), xp, fp)


def smooth_periodic(points: np.ndarray, sigma: float) -> np.ndarray:
    """Periodic Gaussian smoothing of a closed polyline sampled at unit spacing."""
    half = math.ceil(4 * sigma)
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= k.sum()
    if len(points) <= len(k):
        raise RuntimeError('centreline too short for the smoothing kernel')
    out = np.zeros_like(points)
    for j, weight in enumerate(k):
        out += weight * np.roll(points, half - j, axis=0)
    return out


def resample_closed(points: np.ndarray, count: int, start: float = 0.0) -> np.ndarray:
    """``count`` points equally spaced in arc length along a closed polyline, the first at
    arc length ``start`` from its first vertex."""
    closed = np.vstack([points, points[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = (start + np.arange(count) * (cum[-1] / count)) % cum[-1]
    return np.column_stack([np.interp(s, cum, closed[:, 0]), np.interp(s, cum, closed[:, 1])])


def polyline_length(points: np.ndarray) -> float:
    return float(np.hypot(*(np.roll(points, -1, axis=0) - points).T).sum())


def crossings(profile: np.ndarray, centre: int, step: float) -> tuple[float, float] | None:
    """Sub-pixel half-coverage edges either side of ``centre`` in a sampled coverage profile.

    None if the centre is off the road, an edge is not found, or unknown (NaN) coverage lies
    between the edges.
    """
    if not profile[centre] >= 0.5:
        return None
    edges = []
    for direction in (-1, 1):
        i = centre
        while 0 <= i + direction < len(profile) and profile[i + direction] >= 0.5:
            i += direction
        j = i + direction
        if not 0 <= j < len(profile) or math.isnan(profile[j]):
            return None
        a, b = profile[i], profile[j]
        edges.append((i + direction * (a - 0.5) / (a - b)) * step)
    return edges[0], edges[1]


def radial_guess(cover: np.ndarray) -> np.ndarray:
    """Per-angle midpoints of the road crossing, seen from the road's centroid."""
    road = np.nan_to_num(cover) >= 0.5
    ys, xs = np.nonzero(road)
    cx, cy = xs.mean(), ys.mean()
    reach = math.hypot(*cover.shape)
    step = 0.25
    radii = np.arange(0.0, reach, step)
    theta = np.arange(RADIAL_ANGLES) * (2 * math.pi / RADIAL_ANGLES)
    mid = np.zeros(RADIAL_ANGLES)
    valid = np.zeros(RADIAL_ANGLES, dtype=bool)
    for k, t in enumerate(theta):
        prof = sample(cover, cx + radii * math.cos(t), cy + radii * math.sin(t))
        on = np.nan_to_num(prof, nan=0.0) >= 0.5
        runs = np.flatnonzero(np.diff(on.astype(int)) == 1) + 1
        if len(runs) != 1:      # missing (occluded) or ambiguous (several crossings)
            continue
        edges = crossings(prof, int(runs[0]), step)
        if edges is not None:
            mid[k], valid[k] = 0.5 * (edges[0] + edges[1]), True
    r = fill_periodic(mid, valid)
    return np.column_stack([cx + r * np.cos(theta), cy + r * np.sin(theta)])


def normals_of(points: np.ndarray) -> np.ndarray:
    """Unit normals (tangent turned +90 degrees in the y-down frame) of a closed polyline."""
    t = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    t /= np.hypot(*t.T)[:, None]
    return np.column_stack([-t[:, 1], t[:, 0]])


def refine(cover: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Move each point to the middle of the road along its normal: (points, widths or NaN)."""
    step = 0.25
    offsets = np.arange(-NORMAL_REACH, NORMAL_REACH + step / 2, step)
    centre = round(NORMAL_REACH / step)
    normals = normals_of(points)
    shift = np.zeros(len(points))
    width = np.full(len(points), np.nan)
    for k, (p, n) in enumerate(zip(points, normals, strict=True)):
        prof = sample(cover, p[0] + offsets * n[0], p[1] + offsets * n[1])
        edges = crossings(prof, centre, step)
        if edges is not None:
            lo, hi = edges[0] - NORMAL_REACH, edges[1] - NORMAL_REACH
            shift[k], width[k] = 0.5 * (lo + hi), hi - lo
    valid = np.isfinite(width)
    # Reject samples much wider or narrower than the road (junction notch, edge effects).
    median = float(np.median(width[valid]))
    valid &= np.abs(width - median) <= 0.2 * median
    width[~valid] = np.nan
    shift = fill_periodic(shift, valid)
    return points + shift[:, None] * normals, width


def derive_centreline(cover: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """(closed centreline in px, unit spacing; road width px; per-point width samples)."""
    pts = radial_guess(cover)
    pts = resample_closed(pts, round(polyline_length(pts) / STEP_PX))
    pts = smooth_periodic(pts, SMOOTH_SIGMA_PX)
    for _ in range(REFINE_ROUNDS):
        pts, _ = refine(cover, pts)
        pts = smooth_periodic(pts, SMOOTH_SIGMA_PX)
        pts = resample_closed(pts, round(polyline_length(pts) / STEP_PX))
    _, width = refine(cover, pts)
    return pts, float(np.nanmedian(width)), width


# --- icons and the pixel -> feet map ---------------------------------------------------------
def icon_centres(rgb: np.ndarray) -> dict[str, tuple[float, float]]:
    """Pixel centre of each icon's fill colour (bounding-box centre of its largest blob)."""
    out = {}
    for name, (colour, tol) in ICONS.items():
        mask = np.abs(rgb - np.array(colour)).max(axis=-1) <= tol
        if not mask.any():
            raise RuntimeError(f'icon {name} not found in the screenshot')
        ys, xs = np.nonzero(largest_component(mask))
        out[name] = (0.5 * (xs.min() + xs.max()), 0.5 * (ys.min() + ys.max()))
    return out


def nearest_on(points: np.ndarray, xy: tuple[float, float]) -> tuple[float, float, float]:
    """(x, y, arc length from the first vertex) of the closed polyline's point nearest xy."""
    a = points
    ab = np.roll(points, -1, axis=0) - a
    ap = np.asarray(xy) - a
    t = np.clip(np.einsum('ij,ij->i', ap, ab) / np.einsum('ij,ij->i', ab, ab), 0.0, 1.0)
    c = a + ab * t[:, None]
    k = int(np.argmin(np.hypot(*(c - xy).T)))
    seg = np.hypot(*ab.T)
    return float(c[k, 0]), float(c[k, 1]), float(seg[:k].sum() + t[k] * seg[k])


def fit_uniform(px: np.ndarray, ft: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares ft = s * px + o: (s, o, residuals ft - fitted, (N, 2))."""
    n = len(px)
    a = np.zeros((2 * n, 3))
    a[0::2, 0], a[0::2, 1] = px[:, 0], 1.0
    a[1::2, 0], a[1::2, 2] = px[:, 1], 1.0
    sol, *_ = np.linalg.lstsq(a, ft.reshape(-1), rcond=None)
    s, o = float(sol[0]), sol[1:].astype(float)
    return s, o, ft - (s * px + o)


def fit_onto_curve(curve_px: np.ndarray, ft: np.ndarray, s: float,
                   o: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Cross-check: the map that puts the labelled points onto the centreline (iterated
    closest points from (s, o)); along-track position free. (s, o, residuals ft)."""
    res = np.zeros_like(ft)
    for _ in range(100):
        near = np.array([nearest_on(curve_px, tuple((p - o) / s))[:2] for p in ft])
        s_new, o_new, res = fit_uniform(near, ft)
        done = abs(s_new - s) < 1e-12 and np.allclose(o_new, o, rtol=0, atol=1e-10)
        s, o = s_new, o_new
        if done:
            break
    return s, o, res


# --- output --------------------------------------------------------------------------------
def fmt(v: float) -> str:
    """A float rounded to 0.01, printed with two decimals (no negative zero)."""
    return f'{round(float(v), 2) + 0.0:.2f}'


def write_yaml(path: Path, header: list[str], centre_ft: np.ndarray, width_ft: float) -> None:
    lines = [f'# {h}'.rstrip() for h in header]
    lines += [
        'name: course',
        f'width: {fmt(width_ft)}',
        'pickup:',
        f'  x: {PICKUP_FT[0]!r}',
        f'  y: {PICKUP_FT[1]!r}',
        f'  heading: {START_HEADING!r}',
        'houses:',
    ]
    for k, (x, y) in sorted(HOUSES_FT.items()):
        lines += [f'  {k}:', f'    x: {x!r}', f'    y: {y!r}']
    lines.append('centreline:')
    lines += [f'  - [{fmt(x)}, {fmt(y)}]' for x, y in centre_ft]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('\n'.join(lines) + '\n')


# Where each place's label goes relative to its stop point (points of offset, alignment).
LABEL_AT = {'pickup': ((20, 30), 'left'), 'house1': ((-16, 30), 'right'),
            'house2': ((30, -34), 'left'), 'house3': ((24, -34), 'left')}


def write_overlay(path: Path, rgb: np.ndarray, track: Track, s: float, o: np.ndarray) -> None:
    """The screenshot with the derived track drawn over it, in pixel space."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    def to_px(xy: np.ndarray | list[float]) -> np.ndarray:
        return (np.asarray(xy, dtype=float) - o) / s

    h, w = rgb.shape[:2]
    dpi, zoom = 100, 2
    fig = plt.figure(figsize=(zoom * w / dpi, zoom * h / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(rgb.astype(np.uint8), extent=(-0.5, w - 0.5, h - 0.5, -0.5),
              interpolation='nearest')
    closed = np.vstack([track.points, track.points[:1]])
    tang = np.roll(closed, -1, axis=0) - np.roll(closed, 1, axis=0)
    tang[0] = tang[-1] = closed[1] - closed[-2]
    tang /= np.hypot(*tang.T)[:, None]
    left = np.column_stack([tang[:, 1], -tang[:, 0]])      # left of +s in the y-down frame
    for sign in (-1, 1):
        edge = to_px(closed + sign * track.half_width * left)
        ax.plot(edge[:, 0], edge[:, 1], color='tab:blue', lw=1.0,
                label='edges: centreline ± width/2' if sign < 0 else None)
    c = to_px(closed)
    ax.plot(c[:, 0], c[:, 1], color='magenta', lw=1.2, label='derived centreline')
    # Direction of +s from the pickup: the AGV's start heading pi/2, down the left side.
    a, b = to_px(track.point_at(25.0)), to_px(track.point_at(75.0))
    ax.annotate('', b, a, arrowprops={'arrowstyle': '-|>', 'color': 'darkred', 'lw': 2})
    ax.annotate('+s (counter-clockwise),\nstart heading π/2', b, xytext=(14, 0),
                textcoords='offset points', fontsize=11, color='darkred', va='center')
    places = [track.pickup] + [track.houses[k] for k in sorted(track.houses)]
    for i, p in enumerate(places):
        lab, stop = to_px([p.x, p.y]), to_px([p.stop_x, p.stop_y])
        ax.plot(*lab, 'x', color='black', ms=8, mew=2,
                label='labelled point' if i == 0 else None)
        ax.plot(*stop, 'o', mfc='none', mec='red', ms=9, mew=1.8,
                label='stop point (projection onto centreline)' if i == 0 else None)
        xytext, ha = LABEL_AT.get(p.name, ((14, -4), 'left'))
        ax.annotate(f'{p.name}: s = {p.s:.1f} ft', stop, xytext=xytext, ha=ha,
                    textcoords='offset points', fontsize=11, color='darkred',
                    bbox={'boxstyle': 'round,pad=0.2', 'fc': 'white', 'ec': 'none',
                          'alpha': 0.8})
    ax.text(w / 2, h / 2 + 40, f'{track.name}: length {track.length:.1f} ft, '
            f'width {track.width:.2f} ft\n1 px = {s:.4f} ft', ha='center', va='center',
            fontsize=12)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.axis('off')
    ax.legend(loc='center', bbox_to_anchor=(0.5, 0.38), fontsize=12, framealpha=0.9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, metadata={'Software': None})
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Derive the track and write the track file and the overlay."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('screenshot', nargs='?', type=Path, default=DEFAULT_IMAGE,
                        help='the simulator screenshot (default: %(default)s)')
    parser.add_argument('--track-out', type=Path, default=TRACK_OUT)
    parser.add_argument('--overlay-out', type=Path, default=OVERLAY_OUT)
    args = parser.parse_args(argv)

    rgb = load_rgb(args.screenshot)
    cover, _ = segment_road(rgb)
    centre_px, width_px, _ = derive_centreline(cover)

    icons = icon_centres(rgb)
    names = ['pickup', 'house1', 'house2', 'house3']
    labelled = np.array([PICKUP_FT] + [HOUSES_FT[k] for k in (1, 2, 3)])
    centres = np.array([icons[n] for n in names])
    on_road = np.array([nearest_on(centre_px, tuple(c))[:2] for c in centres])
    s, o, res = fit_uniform(on_road, labelled)
    s_c, o_c, res_c = fit_uniform(centres, labelled)
    s_k, o_k, res_k = fit_onto_curve(centre_px, labelled, s, o)

    centre_ft = s * centre_px + o
    # Counter-clockwise on screen (negative shoelace area in y-down), from the pickup's stop.
    x, y = centre_ft[:, 0], centre_ft[:, 1]
    if 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) > 0:
        centre_ft = centre_ft[::-1].copy()
    count = round(polyline_length(centre_ft) / SPACING_FT)
    centre_ft = resample_closed(centre_ft, count, start=nearest_on(centre_ft, PICKUP_FT)[2])
    centre_ft = np.round(centre_ft, 2)
    width_ft = round(s * width_px, 2)
    track = build_track('course', centre_ft, width_ft, PICKUP_FT, HOUSES_FT, START_HEADING)

    def norms(r: np.ndarray) -> str:
        return ', '.join(f'{math.hypot(*v):.2f}' for v in r)

    header = [
        'The APDS course track: feet, screen frame (origin top-left, x right, y down).',
        'GENERATED by scripts/derive_track.py from the simulator screenshot (spec Fig. 7);',
        'do not edit by hand, rerun `python scripts/derive_track.py`. Format: docs/track.md.',
        '',
        f'Pixel -> feet: ft = {s:.6f} * px + ({o[0]:.3f}, {o[1]:.3f}), fitted by least squares',
        'to the four labelled points against where each icon sits on the road (the point of',
        'the pixel centreline nearest the icon centre). Residuals, labelled - fitted, ft:',
    ]
    header += [f'  {n:7s} ({r[0]:+.2f}, {r[1]:+.2f})  |{math.hypot(*r):.2f}|'
               for n, r in zip(names, res, strict=True)]
    header += [
        f'Cross-checks: fit to the icon centres s = {s_c:.6f}, |residuals| {norms(res_c)};',
        f'  labelled points onto the centreline s = {s_k:.6f}, |residuals| {norms(res_k)}.',
        f'Road width {width_px:.2f} px = {width_ft:.2f} ft; length {track.length:.2f} ft in '
        f'{len(centre_ft)} points',
        f'~{SPACING_FT:g} ft apart, counter-clockwise on screen, from the pickup stop point.',
        '',
    ]
    write_yaml(args.track_out, header, centre_ft, width_ft)
    write_overlay(args.overlay_out, rgb, track, s, o)

    print(f'scale {s:.6f} ft/px, offset ({o[0]:.3f}, {o[1]:.3f}) ft; residuals (ft):')
    for n, r, c in zip(names, res, centres, strict=True):
        print(f'  {n:7s} ({r[0]:+.2f}, {r[1]:+.2f})  icon centre px ({c[0]:.1f}, {c[1]:.1f})')
    print(f'  cross-check icon centres: s {s_c:.6f}, o ({o_c[0]:.3f}, {o_c[1]:.3f}), '
          f'|res| {norms(res_c)}')
    print(f'  cross-check onto curve:   s {s_k:.6f}, o ({o_k[0]:.3f}, {o_k[1]:.3f}), '
          f'|res| {norms(res_k)}')
    print(f'width {width_px:.2f} px = {width_ft:.2f} ft, length {track.length:.2f} ft, '
          f'{len(centre_ft)} points')
    for p in [track.pickup] + [track.houses[k] for k in sorted(track.houses)]:
        off = track.project(p.x, p.y).offset
        print(f'  {p.name:7s} s={p.s:8.2f}  stop=({p.stop_x:.2f}, {p.stop_y:.2f})  '
              f'offset {off:+.2f} ft (> 0: left of +s)')
    print(f'wrote {args.track_out} and {args.overlay_out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
