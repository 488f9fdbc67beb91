"""Refinement's hot loop in compiled passes with their gradients written out: the capsule contact
cost and penetration (`capsule_cost`) and the hand's vertex normals (`compiled_vertex_normals`).

`capsule_cost` computes, for every row, the contact cost ``mean |d + asym·relu(d)|`` with
``d = target − capsule_contact(points, anchors, normals, capsule, nearest)`` (`s2contact.geometry.contact`,
`s2contact.refine.diffcontact.contact_cost`) and optionally the penetration ``mean relu(−(p − a)·n − margin)``
against the same nearest anchors, and their exact gradients with respect to points, anchors and
normals: the chain rule of those formulas written out (torch's conventions at kinks: clamps pass the
gradient at their bounds, relu and |x| give 0 at 0, the norm's gradient is 0 at 0). Autograd over
the same formulas makes ~20 passes over (B, M, 3) tensors forward and ~40 backward, plus a scatter
for each gather; this is one compiled pass (numba, float64 inside), rows spread over torch's threads
(`s2contact.geometry.nearest.over_rows`).
"""

from __future__ import annotations

import numba
import numpy as np
import torch

from s2contact.geometry.contact import Capsule
from s2contact.geometry.nearest import over_rows


@numba.njit(nogil=True, cache=True)
def _kernel(
    points,
    anchors,
    normals,
    nearest,
    target,
    top,
    bottom,
    radius,
    asym,
    margin,
    penetration,
    point_grads,
    anchor_grads,
    cost,
    pen,
    grads,
    lo,
    hi,
):
    """Rows lo..hi − 1 of cost, pen (B,) and grads: [contact, penetration] x [points (B, M, 3) (if
    `point_grads`), anchors (B, N, 3), normals (B, N, 3) (if `anchor_grads`)]; float64 arithmetic."""
    g_cp, g_ca, g_cn, g_pp, g_pa, g_pn = grads
    B, M, _ = points.shape
    length = top + bottom
    inv_r, inv_m = 1.0 / radius, 1.0 / M  # reciprocals once: a division costs several multiplications
    for b in range(lo, hi):
        total, depth_total = 0.0, 0.0
        for m in range(M):
            i = nearest[b, m]
            px, py, pz = np.float64(points[b, m, 0]), np.float64(points[b, m, 1]), np.float64(points[b, m, 2])
            ax, ay, az = np.float64(anchors[b, i, 0]), np.float64(anchors[b, i, 1]), np.float64(anchors[b, i, 2])
            nx, ny, nz = np.float64(normals[b, i, 0]), np.float64(normals[b, i, 1]), np.float64(normals[b, i, 2])
            wx, wy, wz = px - ax - top * nx, py - ay - top * ny, pz - az - top * nz  # point - capsule start
            sx, sy, sz = -length * nx, -length * ny, -length * nz  # the capsule axis
            num = wx * sx + wy * sy + wz * sz
            den = sx * sx + sy * sy + sz * sz
            inv_den = 1.0 / den
            t = num * inv_den
            tc = min(max(t, 0.0), 1.0)
            dx, dy, dz = wx - tc * sx, wy - tc * sy, wz - tc * sz
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            x = d * inv_r + 1e-4
            value = 1.0 / x
            delta = target[b, m] - min(value, 1.0)
            e = delta + asym * max(delta, 0.0)
            total += abs(e)
            # the backward of mean |e| through the capsule, as autograd takes it
            g_contact = -np.sign(e) * (1.0 + asym if delta > 0 else 1.0) * inv_m
            g_d = -(g_contact if value <= 1.0 else 0.0) * value * value * inv_r
            k = g_d / d if d > 0 else 0.0
            gdx, gdy, gdz = k * dx, k * dy, k * dz  # gradient of diff = w - tc * axis
            g_t = -(gdx * sx + gdy * sy + gdz * sz) if 0.0 <= t <= 1.0 else 0.0
            g_num = g_t * inv_den
            g_den = -g_num * t
            gwx, gwy, gwz = gdx + g_num * sx, gdy + g_num * sy, gdz + g_num * sz
            gsx = -tc * gdx + g_num * wx + 2.0 * g_den * sx
            gsy = -tc * gdy + g_num * wy + 2.0 * g_den * sy
            gsz = -tc * gdz + g_num * wz + 2.0 * g_den * sz
            if point_grads:
                g_cp[b, m, 0] += gwx
                g_cp[b, m, 1] += gwy
                g_cp[b, m, 2] += gwz
            if anchor_grads:
                g_ca[b, i, 0] -= gwx
                g_ca[b, i, 1] -= gwy
                g_ca[b, i, 2] -= gwz
                g_cn[b, i, 0] -= top * gwx + length * gsx
                g_cn[b, i, 1] -= top * gwy + length * gsy
                g_cn[b, i, 2] -= top * gwz + length * gsz
            if penetration:
                rx, ry, rz = px - ax, py - ay, pz - az
                depth = -(rx * nx + ry * ny + rz * nz) - margin
                if depth > 0:
                    depth_total += depth
                    if point_grads:
                        g_pp[b, m, 0] -= nx * inv_m
                        g_pp[b, m, 1] -= ny * inv_m
                        g_pp[b, m, 2] -= nz * inv_m
                    if anchor_grads:
                        g_pa[b, i, 0] += nx * inv_m
                        g_pa[b, i, 1] += ny * inv_m
                        g_pa[b, i, 2] += nz * inv_m
                        g_pn[b, i, 0] -= rx * inv_m
                        g_pn[b, i, 1] -= ry * inv_m
                        g_pn[b, i, 2] -= rz * inv_m
        cost[b] = total * inv_m
        pen[b] = depth_total * inv_m


class _CapsuleCost(torch.autograd.Function):
    @staticmethod
    def forward(ctx, points, anchors, normals, nearest, target, capsule: Capsule, asym: float, margin: float | None):
        B, M, _ = points.shape
        point_grads, anchor_grads = points.requires_grad, anchors.requires_grad or normals.requires_grad
        none = (1, 1, 3)  # a placeholder for gradients nobody needs
        shapes = [points.shape if point_grads else none] + [anchors.shape if anchor_grads else none] * 2
        shapes += shapes if margin is not None else [none] * 3  # penetration's, with a margin only
        grads = tuple(np.zeros(s, np.float32) for s in shapes)  # float32 sums, as autograd's index_add
        cost, pen = np.empty(B), np.empty(B)
        p, a, n, t = (x.detach().cpu().float().contiguous().numpy() for x in (points, anchors, normals, target))
        idx = nearest.detach().cpu().contiguous().numpy()
        flags = (margin is not None, point_grads, anchor_grads)
        over_rows(_kernel, B, p, a, n, idx, t, capsule.top, capsule.bottom, capsule.radius, asym, margin or 0.0, *flags, cost, pen, grads)
        ctx.grads = [torch.from_numpy(g).to(points.device) for g in grads]
        ctx.flags, ctx.margin = (point_grads, anchor_grads, anchor_grads), margin is not None
        return torch.from_numpy(cost).to(points), torch.from_numpy(pen).to(points)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g_cost, g_pen):
        g_cost, g_pen = g_cost[:, None, None], g_pen[:, None, None]
        grads = []
        for contact, depth, needed in zip(ctx.grads[:3], ctx.grads[3:], ctx.flags):  # used once: scaled in place
            grads.append((contact.mul_(g_cost).add_(depth.mul_(g_pen)) if ctx.margin else contact.mul_(g_cost)) if needed else None)
        return (*grads, None, None, None, None, None)


def capsule_cost(
    points: torch.Tensor,
    anchors: torch.Tensor,
    normals: torch.Tensor,
    nearest: torch.Tensor,
    target: torch.Tensor,
    capsule: Capsule,
    margin: float | None = None,
    asym: float = 2.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(contact cost (B,), penetration (B,)) of `points` (B, M, 3) against the capsules of their
    `nearest` (B, M) `anchors` (B, N, 3) with `normals` (B, N, 3), towards `target` contact (B, M).

    Missing contact (target above current) costs ``1 + asym`` times as much as excess contact. The
    penetration is ``mean relu(−(p − a)·n − margin)`` over the points, zeros when `margin` is None.
    Differentiable once in points, anchors and normals (see the module docstring).
    """
    return _CapsuleCost.apply(points, anchors, normals, nearest, target, capsule, asym, margin)


@numba.njit(nogil=True, cache=True)
def _normals_forward(verts, faces, raw, unit, lo, hi) -> None:
    """raw (B, V, 3): sums of the incident faces' (v1 − v0) x (v2 − v0); unit: raw / max(|raw|, 1e-12)."""
    for b in range(lo, hi):
        for f in range(faces.shape[0]):
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            ax, ay, az = verts[b, i1, 0] - verts[b, i0, 0], verts[b, i1, 1] - verts[b, i0, 1], verts[b, i1, 2] - verts[b, i0, 2]
            bx, by, bz = verts[b, i2, 0] - verts[b, i0, 0], verts[b, i2, 1] - verts[b, i0, 1], verts[b, i2, 2] - verts[b, i0, 2]
            cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
            for i in (i0, i1, i2):
                raw[b, i, 0] += cx
                raw[b, i, 1] += cy
                raw[b, i, 2] += cz
        for v in range(verts.shape[1]):
            norm = max(np.sqrt(raw[b, v, 0] ** 2 + raw[b, v, 1] ** 2 + raw[b, v, 2] ** 2), 1e-12)
            for d in range(3):
                unit[b, v, d] = raw[b, v, d] / norm


@numba.njit(nogil=True, cache=True)
def _normals_backward(verts, faces, raw, unit, grad, out, lo, hi) -> None:
    """out (B, V, 3): the gradient of the unit normals' loss (`grad`) with respect to the vertices."""
    for b in range(lo, hi):
        g_raw = np.empty((verts.shape[1], 3))
        for v in range(verts.shape[1]):
            norm = np.sqrt(raw[b, v, 0] ** 2 + raw[b, v, 1] ** 2 + raw[b, v, 2] ** 2)
            along = unit[b, v, 0] * grad[b, v, 0] + unit[b, v, 1] * grad[b, v, 1] + unit[b, v, 2] * grad[b, v, 2]
            for d in range(3):  # normalize's backward; below its eps it divides by the constant eps
                g_raw[v, d] = (grad[b, v, d] - unit[b, v, d] * along) / norm if norm > 1e-12 else grad[b, v, d] / 1e-12
        for f in range(faces.shape[0]):
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            ax, ay, az = verts[b, i1, 0] - verts[b, i0, 0], verts[b, i1, 1] - verts[b, i0, 1], verts[b, i1, 2] - verts[b, i0, 2]
            bx, by, bz = verts[b, i2, 0] - verts[b, i0, 0], verts[b, i2, 1] - verts[b, i0, 1], verts[b, i2, 2] - verts[b, i0, 2]
            gx = g_raw[i0, 0] + g_raw[i1, 0] + g_raw[i2, 0]
            gy = g_raw[i0, 1] + g_raw[i1, 1] + g_raw[i2, 1]
            gz = g_raw[i0, 2] + g_raw[i1, 2] + g_raw[i2, 2]
            # c = a x b: dL/da = b x g, dL/db = g x a
            gax, gay, gaz = by * gz - bz * gy, bz * gx - bx * gz, bx * gy - by * gx
            gbx, gby, gbz = gy * az - gz * ay, gz * ax - gx * az, gx * ay - gy * ax
            out[b, i1, 0] += gax
            out[b, i1, 1] += gay
            out[b, i1, 2] += gaz
            out[b, i2, 0] += gbx
            out[b, i2, 1] += gby
            out[b, i2, 2] += gbz
            out[b, i0, 0] -= gax + gbx
            out[b, i0, 1] -= gay + gby
            out[b, i0, 2] -= gaz + gbz


class _VertexNormals(torch.autograd.Function):
    @staticmethod
    def forward(ctx, verts, faces):
        v = verts.detach().cpu().float().contiguous().numpy()
        f = faces.cpu().contiguous().numpy()
        raw, unit = np.zeros(v.shape, np.float32), np.empty(v.shape, np.float32)
        over_rows(_normals_forward, v.shape[0], v, f, raw, unit)
        ctx.arrays = (v, f, raw, unit)
        return torch.from_numpy(unit).to(verts.device)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):
        v, f, raw, unit = ctx.arrays
        out = np.zeros(v.shape, np.float32)
        over_rows(_normals_backward, v.shape[0], v, f, raw, unit, grad.detach().cpu().float().contiguous().numpy(), out)
        return torch.from_numpy(out).to(grad.device), None


def compiled_vertex_normals(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """`s2contact.data.vertex_normals` (area-weighted unit normals (B, V, 3) of meshes `verts`
    (B, V, 3) with `faces` (F, 3)) in one compiled pass each way, differentiable once."""
    return _VertexNormals.apply(verts, faces)
