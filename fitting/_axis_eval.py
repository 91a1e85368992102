"""Fast evaluation of the spatial model: one piece lookup per moving axis (private).

Two straightness components share each moving axis (``XY``/``XZ`` move with X, ``YX``/``YZ`` with
Y, ``ZX``/``ZY`` with Z). :class:`AxisEvaluator` merges the breakpoints of the components of one
axis into a single set and re-expresses every component *exactly* on the merged pieces (a
polynomial restricted to a sub-interval is still one polynomial: a Taylor shift of its
coefficients). Evaluation then locates the piece of each point once per axis instead of once per
component, and each component only gathers its coefficients and runs Horner.

Nothing here is serialised: the merged form is derived from the components' own
:class:`~fitting._ppoly.PiecewisePoly` objects (built once, cached by
:class:`~fitting.spatial.SpatialModel`).

Piece lookup (:class:`CellLocator`)
-----------------------------------
Positions are mapped to a uniform cell coordinate ``t = p * scale + offset`` (float ops in
exactly this order, both when building the tables and when evaluating, so the map is the same
monotone function of p in both places). Cells are at most as wide as the shortest piece, so a
cell usually holds at most one interior breakpoint; per cell ``j`` the tables hold ``base[j]``,
the number of interior breakpoints in cells before ``j``, and ``thr[r, j]``, the r-th interior
breakpoint inside cell ``j`` (``+inf`` if none). Because ``t`` is monotone in ``p``,

    piece(p) = base[j] + sum_r (p >= thr[r, j]),      j = floor(t(p))

is exactly ``searchsorted(breaks, p, 'right') - 1`` (last piece closed): breakpoints in earlier
cells are below p, in later cells above p, and the ones in cell j are compared in mm.

Local variable and coefficients
-------------------------------
Merged coefficients are stored in powers of ``w = p - breaks[k]`` (mm, highest power first, as
:class:`scipy.interpolate.PPoly`), so the local variable costs one gather and one subtraction.
Horner in ``w`` on ``[0, h_k]`` has the same relative rounding as Horner in the normalised
``u = w / h_k`` of :class:`~fitting._ppoly.PiecewisePoly`. The coefficients of a piece are
gathered as one row (:func:`coefficient_blocks`), not one gather per power.

Cost per point and axis (two cubic components): ~10 numpy passes for the lookup, one row gather
and 6 multiply/add passes per component; about 80 ns per point for all six components on the
dev machine, against about 200 ns for six independent :class:`PiecewisePoly` evaluations.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CellLocator", "AxisEvaluator", "restrict_to_breaks", "coefficient_blocks",
           "make_buffers", "CHUNK"]

#: Cap on the number of lookup cells: 65 536 cells of (intp, float64) = 1 MB, L2-resident.
MAX_CELLS = 1 << 16
#: Evaluation chunk (points). The scratch buffers (:func:`make_buffers`, 14 values per point:
#: 1.8 MB for 16 384 points) stay in one core's 2 MB L2 cache across the ~25 passes per axis.
#: Measured on the 2-core dev machine (lsq paper model, CPU time, best of 5, million points/s):
#: 4k 10-11, 8k 11-12, 16k 12-14, 32k 12, 64k 9-10; smaller chunks pay numpy's per-call
#: overhead (~1 us per ufunc call), larger ones spill out of L2.
CHUNK = 1 << 14
#: Widest coefficient block gathered per row (4 doubles = 32 bytes, :func:`coefficient_blocks`).
BLOCK = 4


def restrict_to_breaks(pp, breaks_mm: np.ndarray) -> np.ndarray:
    """Coefficients of ``pp`` on the pieces of a finer breakpoint set, in powers of ``p - b_q``.

    Parameters
    ----------
    pp : PiecewisePoly
        Degree k, breakpoints ``pp.breaks_mm`` all contained in ``breaks_mm``.
    breaks_mm : (M+1,) float
        Strictly increasing merged breakpoints, mm; a superset of ``pp.breaks_mm``, possibly
        extending beyond its domain.

    Returns
    -------
    (M, k+1) float
        Entry (q, r) is the coefficient of ``(p - breaks_mm[q])**(k - r)`` on merged piece q, in
        um/mm^(k-r). Pieces outside ``pp``'s domain hold its end value (degree 0), the value
        ``pp`` itself returns there.
    """
    b, c = pp.breaks_mm, pp.coef_um
    k = c.shape[1] - 1
    s = breaks_mm[:-1]  # left end of each merged piece
    i = np.clip(np.searchsorted(b, s, side="right") - 1, 0, b.size - 2)  # original piece
    h = b[i + 1] - b[i]
    u0 = (s - b[i]) / h  # merged piece start in the original normalised variable, [0, 1)
    q = c[i].copy()  # (M, k+1), highest power first
    # Taylor shift q(u) -> q(u0 + u) by repeated synthetic division (Knuth, TAOCP vol. 2,
    # §4.6.4); u0 == 0 (merged piece starting at an original breakpoint) leaves q unchanged.
    for r in range(k):
        for j in range(1, k + 1 - r):
            q[:, j] += u0 * q[:, j - 1]
    q /= h[:, None] ** np.arange(k, -1, -1)[None, :]  # u = (p - s) / h  ->  powers of (p - s)
    held = pp(np.array([b[0], b[-1]]))  # the values pp holds beyond its ends
    for mask, v in ((s < b[0], held[0]), (s >= b[-1], held[1])):
        q[mask] = 0.0
        q[mask, -1] = v
    return q


class CellLocator:
    """Exact O(1) piece lookup for fixed breakpoints (module docstring).

    Parameters
    ----------
    breaks_mm : (M+1,) float
        Strictly increasing breakpoints, mm.
    """

    __slots__ = ("breaks_mm", "lo_mm", "hi_mm", "scale", "offset", "base", "thr")

    def __init__(self, breaks_mm: np.ndarray):
        b = np.ascontiguousarray(breaks_mm, dtype=float)
        self.breaks_mm = b
        self.lo_mm, self.hi_mm = float(b[0]), float(b[-1])
        length = self.hi_mm - self.lo_mm
        n_target = int(min(np.ceil(length / np.diff(b).min()) + 1, MAX_CELLS))
        self.scale = n_target / length  # cells per mm
        self.offset = -(self.lo_mm * self.scale)  # t(lo) == 0 exactly
        n_cells = int(self._cell_coord(np.array([self.hi_mm]))[0]) + 1
        inner = b[1:-1]
        cell = self._cell_coord(inner).astype(np.intp)  # non-decreasing (t is monotone)
        self.base = np.searchsorted(cell, np.arange(n_cells), side="left").astype(np.intp)
        extra = int(np.bincount(cell, minlength=1).max()) if inner.size else 0
        self.thr = np.full((extra, n_cells), np.inf)
        rank = np.arange(inner.size) - self.base[cell]  # position of the break within its cell
        self.thr[rank, cell] = inner

    def _cell_coord(self, p: np.ndarray) -> np.ndarray:
        """t(p) with the same two float operations as :meth:`locate`."""
        t = np.multiply(p, self.scale)
        if self.offset:  # adding -0.0 (lo == 0) is the identity: skipped in both places
            np.add(t, self.offset, out=t)
        return t

    def locate(self, p, pc, t, j, k, g, cmp) -> None:
        """Clip positions to the domain and find their pieces, in preallocated buffers.

        Parameters
        ----------
        p : (n,) float
            Positions, mm (any values; NaN gives a valid index and NaN in ``pc``).
        pc, t, g : (n,) float buffers
            Out: ``pc`` positions clipped to ``[breaks[0], breaks[-1]]`` (mm), ``t`` the cell
            coordinate; ``g`` is scratch.
        j, k, cmp : (n,) intp buffers
            Out: ``k`` piece index in ``[0, M-1]``; ``j`` (cell) and ``cmp`` are scratch.
        """
        np.clip(p, self.lo_mm, self.hi_mm, out=pc)  # 'hold'; NaN stays NaN
        np.multiply(pc, self.scale, out=t)
        if self.offset:
            np.add(t, self.offset, out=t)
        with np.errstate(invalid="ignore"):  # NaN positions: any cell will do (see above)
            np.copyto(j, t, casting="unsafe")  # floor, as t >= 0
        # mode='clip': indices are in range by construction (NaN -> any valid cell); it also
        # skips numpy's bounds check, the fastest take.
        np.take(self.base, j, out=k, mode="clip")
        for row in self.thr:
            np.take(row, j, out=g, mode="clip")
            np.greater_equal(pc, g, out=cmp)
            np.add(k, cmp, out=k)


def coefficient_blocks(q: np.ndarray) -> tuple:
    """Split per-piece coefficients (M, k+1) into C-contiguous column blocks for row gathers.

    ``np.take(block, k, axis=0)`` copies whole rows. Measured on the dev machine (numpy 2.4):
    rows of 8, 16 and 32 bytes cost about the same, ~2 ns per point, 64-byte rows ~6 ns. So the
    columns are padded with *leading* zero coefficients (Horner then starts from exact zeros:
    ``0 * w + c == c``) to 1, 2 or a multiple of 4 columns and cut into blocks of at most 4.

    Returns
    -------
    tuple of (M, width) float arrays, width in {1, 2, 4}, highest powers first.
    """
    ncol = q.shape[1]
    width = ncol if ncol <= 2 else -(-ncol // BLOCK) * BLOCK
    padded = np.zeros((q.shape[0], width))
    padded[:, width - ncol:] = q
    step = min(width, BLOCK)
    return tuple(np.ascontiguousarray(padded[:, i:i + step]) for i in range(0, width, step))


class AxisEvaluator:
    """The components of one moving axis, merged on common pieces.

    Parameters
    ----------
    shapes : sequence of (direction, PiecewisePoly)
        Component shapes in evaluation order; ``direction`` is the output index 0/1/2 (dx, dy,
        dz) the component's value adds to.
    """

    __slots__ = ("locator", "directions", "blocks")

    def __init__(self, shapes):
        breaks = np.unique(np.concatenate([pp.breaks_mm for _, pp in shapes]))
        self.locator = CellLocator(breaks)
        self.directions = tuple(d for d, _ in shapes)
        #: per component, coefficient blocks (M, width) in powers of (p - breaks[q]) mm, um
        self.blocks = tuple(coefficient_blocks(restrict_to_breaks(pp, breaks)) for _, pp in shapes)

    def add_into(self, p, outs, started, buf) -> None:
        """Add each component's value at positions ``p`` (n,) mm into ``outs[direction]`` (um).

        ``started[d]`` False means ``outs[d]`` holds garbage and is overwritten (then set True);
        ``buf`` holds scratch buffers of at least n rows (:func:`make_buffers`).
        """
        n = p.size
        pc, w, g, acc = buf["pc"][:n], buf["w"][:n], buf["g"][:n], buf["acc"][:n]
        j, k, cmp = buf["j"][:n], buf["k"][:n], buf["cmp"][:n]
        loc = self.locator
        loc.locate(p, pc, w, j, k, g, cmp)
        np.take(loc.breaks_mm, k, out=g, mode="clip")
        np.subtract(pc, g, out=w)  # local variable p - b_k, mm
        for d, blocks in zip(self.directions, self.blocks):
            first = not started[d]
            dst = outs[d] if first else acc
            _horner(blocks, k, w, dst, buf, n)
            if first:
                started[d] = True
            else:
                np.add(outs[d], acc, out=outs[d])


def _horner(blocks, k, w, dst, buf, n) -> None:
    """dst (n,) = sum_r c_r(k) w^(K-r) by Horner, coefficients gathered a block of rows at a time.

    The first coefficient starts the recursion (``dst = c_0 * w + c_1``) so no copy is needed.
    """
    started = False
    for blk in blocks:
        gb = buf[f"G{blk.shape[1]}"][:n]
        np.take(blk, k, axis=0, out=gb, mode="clip")
        cols = iter(gb.T)  # (n,) strided views
        if not started:
            c0 = next(cols)
            if blk.shape[1] == 1:  # degree 0
                np.copyto(dst, c0)
                return
            np.multiply(c0, w, out=dst)
            np.add(dst, next(cols), out=dst)
            started = True
        for c in cols:
            np.multiply(dst, w, out=dst)
            np.add(dst, c, out=dst)


def make_buffers(n: int) -> dict:
    """Scratch buffers of n rows for :meth:`AxisEvaluator.add_into`: floats ``pc w g acc``
    (n,), ints ``j k cmp`` (n,), coefficient gathers ``G1 G2 G4`` (n, width)."""
    f = {name: np.empty(n) for name in ("pc", "w", "g", "acc")}
    f.update({name: np.empty(n, dtype=np.intp) for name in ("j", "k", "cmp")})
    f.update({f"G{wd}": np.empty((n, wd)) for wd in (1, 2, BLOCK)})
    return f
