"""A scene in 3-D inside an HTML page: the cloud's points coloured by segment, the table and
each object's box, turned by dragging, zoomed by the wheel, and each object's class and
probabilities shown when the pointer is over it.

The viewer is a few dozen lines of plain JavaScript drawing on a 2-D canvas, written here,
not a library: the page must work offline and stay small (Plotly's bundle alone is 3.5 MB a
page, three.js needs a build step), and points, boxes and a tooltip are all it draws. Points
are thinned to :data:`MAX_POINTS` and written in millimetres, so a view is a few hundred
kilobytes.
"""

from __future__ import annotations

import html
import json

import numpy as np

from ..core.colours import SEGMENT_COLOURS, verdict_colour
from ..core.geometry import footprint_corners
from ..core.scene import TABLE_CLASS
from .plots import SceneFigure

MAX_POINTS = 12000
"""Points drawn in one view at most (every k-th of the cloud's subsample)."""

VIEWER_JS = """
function pqsrView(id, data) {
  const canvas = document.getElementById(id), tip = document.getElementById(id + '-tip');
  const ctx = canvas.getContext('2d');
  let yaw = -0.6, pitch = 0.9, zoom = 1.0, drag = null, boxes2d = [];
  const c = data.centre, span = data.span;
  function project(p) {
    const x = p[0] - c[0], y = p[1] - c[1], z = p[2] - c[2];
    const cx = Math.cos(yaw) * x - Math.sin(yaw) * y, cy = Math.sin(yaw) * x + Math.cos(yaw) * y;
    const depth = Math.cos(pitch) * cy + Math.sin(pitch) * z;
    const up = -Math.sin(pitch) * cy + Math.cos(pitch) * z;
    const s = zoom * Math.min(canvas.width, canvas.height) / span;
    return [canvas.width / 2 + s * cx, canvas.height / 2 - s * up, depth];
  }
  function draw() {
    ctx.fillStyle = '#ffffff'; ctx.fillRect(0, 0, canvas.width, canvas.height);
    for (let i = 0; i < data.points.length; i += 3) {
      const p = data.points;
      const q = project([p[i] / 1000, p[i + 1] / 1000, p[i + 2] / 1000]);
      ctx.fillStyle = data.palette[data.colours[i / 3]];
      ctx.fillRect(q[0], q[1], 1.6, 1.6);
    }
    boxes2d = [];
    for (const box of data.boxes) {
      const q = box.corners.map(project);
      ctx.strokeStyle = box.colour; ctx.lineWidth = box.table ? 1 : 1.6;
      ctx.beginPath();
      const edges = [[0,1],[1,2],[2,3],[3,0],[4,5],[5,6],[6,7],[7,4],[0,4],[1,5],[2,6],[3,7]];
      for (const [a, b] of edges) {
        ctx.moveTo(q[a][0], q[a][1]); ctx.lineTo(q[b][0], q[b][1]);
      }
      ctx.stroke();
      if (!box.table) {
        const xs = q.map(p => p[0]), ys = q.map(p => p[1]);
        boxes2d.push([Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys), box]);
      }
    }
  }
  canvas.addEventListener('mousedown', e => { drag = [e.clientX, e.clientY]; });
  window.addEventListener('mouseup', () => { drag = null; });
  canvas.addEventListener('mousemove', e => {
    const r = canvas.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top;
    if (drag) {
      yaw += (e.clientX - drag[0]) * 0.01; pitch += (e.clientY - drag[1]) * 0.01;
      pitch = Math.max(0, Math.min(Math.PI / 2, pitch)); drag = [e.clientX, e.clientY]; draw();
    }
    const hit = boxes2d.filter(b => x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3])
      .sort((a, b) => (a[2] - a[0]) * (a[3] - a[1]) - (b[2] - b[0]) * (b[3] - b[1]))[0];
    if (hit) {
      tip.textContent = hit[4].text; tip.style.display = 'block';
      tip.style.left = (x + 12) + 'px'; tip.style.top = (y + 12) + 'px';
    } else { tip.style.display = 'none'; }
  });
  canvas.addEventListener('wheel', e => {
    e.preventDefault(); zoom *= e.deltaY < 0 ? 1.1 : 1 / 1.1; draw();
  }, {passive: false});
  draw();
}
"""
"""The viewer, once a page: ``pqsrView(id, data)`` draws one scene on canvas ``id``."""


def scene_3d_html(figure: SceneFigure, element_id: str) -> str:
    """One scene's 3-D view: a canvas, its tooltip and the call that draws it (the page must
    hold :data:`VIEWER_JS` once). Objects are boxes (red where wrong, green where context put
    them right); hovering one shows its caption's lines.

    Returns
    -------
    str
        An HTML fragment; no network is needed to show it.
    """
    scene = figure.scene
    corners2d = footprint_corners(scene.centres, scene.rotations, scene.extents)
    boxes = []
    changed = figure.changed or [False] * len(scene)
    for i, obj in enumerate(scene.objects):
        bottom = float(obj.centre[2] - obj.extents[2] / 2)
        top = float(obj.centre[2] + obj.extents[2] / 2)
        ring = corners2d[i]
        corners = [[*p, bottom] for p in ring.tolist()] + [[*p, top] for p in ring.tolist()]
        table = obj.label == TABLE_CLASS
        colour = verdict_colour(bool(figure.wrong[i]), bool(changed[i]))
        text = (figure.details[i] if figure.details else figure.captions[i]) or obj.id
        boxes.append(
            {"corners": np.round(corners, 3).tolist(), "colour": "#888888" if table else colour,
             "table": table, "text": text.replace("\n", "; ")}
        )  # fmt: skip
    points, colours = np.zeros((0, 3)), np.zeros(0, dtype=int)
    view = figure.view
    if view is not None and view.heights is not None and len(view.points):
        step = max(1, len(view.points) // MAX_POINTS)
        points = np.column_stack([view.points[::step], view.heights[::step]])
        segments = view.segments[::step]
        colours = np.where(segments < 0, len(SEGMENT_COLOURS), segments % len(SEGMENT_COLOURS))
    every = np.array([c for b in boxes for c in b["corners"]] or [[0.0, 0.0, 0.0]])
    low, high = every.min(axis=0), every.max(axis=0)
    if len(points):  # the table and what stands on it: not the floor beneath or beyond
        keep = np.all(
            (points[:, :2] >= low[:2] - 0.05) & (points[:, :2] <= high[:2] + 0.05), axis=1
        )
        keep &= points[:, 2] > -0.02
        points, colours = points[keep], colours[keep]
    data = {
        "points": np.round(points * 1000).astype(int).reshape(-1).tolist(),
        "colours": colours.astype(int).tolist(),
        "palette": [*SEGMENT_COLOURS, "#c8c8c8"],
        "boxes": boxes,
        "centre": ((low + high) / 2).round(3).tolist(),
        "span": float(max(np.max(high - low), 0.2)) * 1.1,
    }
    name = html.escape(element_id)
    return (
        f'<div class="view3d" style="position:relative;display:inline-block">'
        f'<canvas id="{name}" width="720" height="480" style="border:1px solid #ccc;'
        f'cursor:grab"></canvas><div id="{name}-tip" class="tip" style="display:none;'
        "position:absolute;background:#fffbe6;border:1px solid #999;padding:2px 6px;"
        'font-size:12px;pointer-events:none;white-space:nowrap"></div></div>'
        f"<script>pqsrView({json.dumps(element_id)}, {json.dumps(data)});</script>"
    )


def viewer_script() -> str:
    """The ``<script>`` with :data:`VIEWER_JS`, for a page's head."""
    return f"<script>{VIEWER_JS}</script>"
