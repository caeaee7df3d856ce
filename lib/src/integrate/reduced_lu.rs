//! A sparse linear solver for the Newton matrices of the constrained DAE that eliminates the
//! position and velocity rows before factorising.
//!
//! # The system
//!
//! With joints, y = [q, v, a, λ] ([`Layout`]) and the mass is diag(I, I, 0, 0), so diffsol's
//! Newton matrix A = M_y − c·J has, in rows and columns (q, v, a, λ), the block form
//!
//! ```text
//!   ⎡ A_qq  A_qv   0     0   ⎤   A_qq = I − c·∂(N v)/∂q   (block diagonal: 1×1, and each body's
//!   ⎢  0    A_vv  A_va   0   ⎥                             4×4 quaternion block)
//!   ⎢ A_aq  A_av  A_aa  A_aλ ⎥   A_qv = −c·N,  A_vv = I,  A_va = −c·I
//!   ⎣ A_λq  A_λv  A_λa  A_λλ ⎦   (the a and λ rows are algebraic: mass 0)
//! ```
//!
//! Writing R = (a, λ) for the last nv + nc unknowns, A·x = r is solved as
//!
//! ```text
//!   t   = A_vv⁻¹ r_v,   z = A_qq⁻¹ (r_q − A_qv t)
//!   S x_R = r_R − A_Rv t − A_Rq z,        S = A_RR − A_Rv P + A_Rq W   (reduced, nv + nc)
//!   δv  = t − P δa,      δq = A_qq⁻¹ (r_q − A_qv δv)
//! ```
//!
//! with P = A_vv⁻¹ A_va and W = A_qq⁻¹ A_qv P. Nothing numerical is assumed beyond this block
//! structure: every block is read from the matrix diffsol assembles, by index ranges of its CSC
//! pattern, so the solve is exact (up to round-off) for whatever J the DAE provides.
//! [`ReducedLu`] checks the structure once, on the pattern, in `set_sparsity`:
//!
//! - q rows have entries in q and v columns only; v rows have the v diagonal and a columns only
//!   (A_vv is only required to be *diagonal*, so the consistent-initialisation matrix, which
//!   has −I there, is handled too);
//! - the graph of A_qq splits into connected components of at most [`MAX_QBLOCK`] unknowns
//!   (found from the pattern, so which q rows are quaternion rows need not be passed), each
//!   one structurally non-singular if it is a single unknown.
//!
//! If any check fails, or no layout was announced ([`LayoutGuard`]), or the matrix size is not
//! the layout's n (diffsol's consistent-initialisation solve), or the layout has no joints, the
//! solver delegates everything to diffsol's [`FaerSparseLU`] on the full matrix. At each
//! factorisation a zero pivot in A_vv or A_qq (never seen; the blocks are I-like) or a failed
//! factorisation of S switches that one linearisation to the full LU as well, so the
//! elimination never makes a solvable system unsolvable.
//!
//! S's pattern (the symbolic product of the block patterns) and faer's symbolic LU of S are
//! computed once in `set_sparsity`; `set_linearisation` refills the values, factors the small
//! dense A_qq blocks and S; `solve_in_place` does not allocate. The transpose solve (used by
//! diffsol's adjoint sensitivities only, not by this crate) is delegated to the full LU.
//!
//! # Measured
//!
//! Taut Kevlar case (`models/kevlar-taut-rotating.toml`, 50 ANCF elements, n = 962, nnz(A)
//! 14,288): S is 324 × 324 with 5,568 entries, and each solve also multiplies the 11,028
//! entries of [A_Rq A_Rv]. Over 0.5 s the integration took 0.35 → 0.23 s (ESDIRK547), 0.17 →
//! 0.10 s (ESDIRK34), 0.20 → 0.12 s (TR-BDF2), 0.17 → 0.08 s (BDF, order ≤ 2), with identical
//! step, residual and Jacobian counts and target |ω| within 1e-13 (BDF2: 8e-11, a round-off
//! difference amplified by that run; two summation orders of this solver differ by as much).
//! The linear algebra went from 68 % of the run (faer's solve and row permutation on the full
//! matrix) to 50 % (the [A_Rq A_Rv] products 34 %, faer's solve on S 16 %).
//!
//! # How the solver learns the layout
//!
//! diffsol constructs linear solvers itself with `LS::default()`, deep inside
//! `bdf_solver`/`sdirk_solver`/the state constructors, so the layout cannot be passed as a
//! value. [`LayoutGuard`] sets a thread-local layout for its lifetime (the implicit adapter
//! holds one for the whole run, restoring the previous value on drop, also when unwinding), and
//! `set_sparsity` reads it. Inferring nq, nv, nc from the pattern alone would be fragile (the v
//! rows' pattern looks like any identity block), and a wrong guess would be caught only by the
//! structure checks, so the layout is announced explicitly and everything else is read from
//! the pattern.

use std::cell::{Cell, RefCell};

use diffsol::{
    FaerContext, FaerSparseLU, FaerSparseMat, FaerVec, LaError, Matrix, MatrixCommon, Vector,
};
use diffsol_la::{LinearOp as LaLinearOp, LinearSolver as LaLinearSolver};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::reborrow::Reborrow;
use faer::sparse::linalg::lu::{factorize_symbolic_lu, LuRef, NumericLu, SymbolicLu};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par};

use crate::dae::Layout;

/// Largest connected block of A_qq that is eliminated (a body's quaternion block has 4).
pub const MAX_QBLOCK: usize = 8;

const NONE: usize = usize::MAX;

thread_local! {
    static LAYOUT: Cell<Option<Layout>> = const { Cell::new(None) };
    static STATS: Cell<ReducedLuStats> = const { Cell::new(ReducedLuStats::ZERO) };
}

/// Announces the DAE layout to the [`ReducedLu`]s set up on this thread while the guard lives.
///
/// Nested guards restore the previous value when dropped; `LayoutGuard::new(None)` switches the
/// reduced solver off (every [`ReducedLu`] set up meanwhile delegates to [`FaerSparseLU`]).
#[must_use = "the layout is withdrawn when the guard is dropped"]
pub struct LayoutGuard {
    previous: Option<Layout>,
}

impl LayoutGuard {
    /// Sets the layout (or none) until the guard is dropped.
    pub fn new(layout: Option<Layout>) -> LayoutGuard {
        LayoutGuard {
            previous: LAYOUT.with(|l| l.replace(layout)),
        }
    }
}

impl Drop for LayoutGuard {
    fn drop(&mut self) {
        LAYOUT.with(|l| l.set(self.previous));
    }
}

/// Counts of this thread's [`ReducedLu`] set-ups and factorisations by path, for checking
/// which path a run took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReducedLuStats {
    /// `set_sparsity` calls that chose the reduced path.
    pub reduced_setups: usize,
    /// `set_sparsity` calls that delegated to the full LU.
    pub full_setups: usize,
    /// Factorisations of the reduced system S.
    pub reduced_factorisations: usize,
    /// Factorisations of the full matrix (delegated set-ups, or a reduced set-up's fallback).
    pub full_factorisations: usize,
    /// Of those, fallbacks of a reduced set-up (zero pivot in A_vv/A_qq or S not factorable).
    pub numeric_fallbacks: usize,
}

impl ReducedLuStats {
    const ZERO: ReducedLuStats = ReducedLuStats {
        reduced_setups: 0,
        full_setups: 0,
        reduced_factorisations: 0,
        full_factorisations: 0,
        numeric_fallbacks: 0,
    };
}

/// This thread's counts since the last [`reset_stats`].
pub fn stats() -> ReducedLuStats {
    STATS.with(|s| s.get())
}

/// Zeroes this thread's counts.
pub fn reset_stats() {
    STATS.with(|s| s.set(ReducedLuStats::ZERO));
}

fn count(f: impl FnOnce(&mut ReducedLuStats)) {
    STATS.with(|s| {
        let mut v = s.get();
        f(&mut v);
        s.set(v);
    });
}

/// The linear solver: see the module docs.
#[derive(Default)]
pub struct ReducedLu {
    mode: Mode,
}

#[derive(Default)]
enum Mode {
    #[default]
    Unset,
    Full(Box<FaerSparseLU<f64>>, String),
    Reduced(Box<Reduced>),
}

impl ReducedLu {
    /// Whether the last `set_sparsity` chose the reduced path.
    pub fn is_reduced(&self) -> bool {
        matches!(self.mode, Mode::Reduced(_))
    }

    /// Why the last `set_sparsity` delegated to the full LU (`None` on the reduced path).
    pub fn fallback_reason(&self) -> Option<&str> {
        match &self.mode {
            Mode::Full(_, why) => Some(why),
            _ => None,
        }
    }

    /// Sizes of the A_qq blocks with more than one unknown (`None` unless on the reduced path).
    pub fn qblock_sizes(&self) -> Option<Vec<usize>> {
        match &self.mode {
            Mode::Reduced(r) => Some(r.qblocks.iter().map(|b| b.idx.len()).collect()),
            _ => None,
        }
    }

    /// Size and number of stored entries of the reduced system S, and the number of entries of
    /// [A_Rq A_Rv] that each solve multiplies (`None` unless on the reduced path).
    pub fn reduced_size(&self) -> Option<(usize, usize, usize)> {
        match &self.mode {
            Mode::Reduced(r) => Some((r.nr, r.s.val().len(), r.rqv_rows.val.len())),
            _ => None,
        }
    }
}

/// A sub-block of A in CSC form: local column, local row, position in A's values, value.
#[derive(Debug, Default)]
struct Block {
    ptr: Vec<usize>,
    row: Vec<usize>,
    pos: Vec<usize>,
    val: Vec<f64>,
}

impl Block {
    fn new() -> Block {
        Block {
            ptr: vec![0],
            ..Block::default()
        }
    }
    fn push(&mut self, row: usize, pos: usize) {
        self.row.push(row);
        self.pos.push(pos);
    }
    fn end_col(&mut self) {
        self.ptr.push(self.row.len());
        self.val.resize(self.row.len(), 0.0);
    }
    fn refill(&mut self, a: &[f64]) {
        for (v, &p) in self.val.iter_mut().zip(&self.pos) {
            *v = a[p];
        }
    }
    #[inline]
    fn range(&self, j: usize) -> std::ops::Range<usize> {
        self.ptr[j]..self.ptr[j + 1]
    }
}

/// A sub-block of A in CSR form (for the gathers of the solve): local row, column, position in
/// A's values, value.
#[derive(Debug, Default)]
struct Csr {
    ptr: Vec<usize>,
    col: Vec<usize>,
    pos: Vec<usize>,
    val: Vec<f64>,
}

impl Csr {
    /// From (row, column, position) entries; within a row the entries keep their order.
    fn from_entries(nrows: usize, entries: &[(usize, usize, usize)]) -> Csr {
        let mut ptr = vec![0; nrows + 1];
        for &(r, _, _) in entries {
            ptr[r + 1] += 1;
        }
        for r in 0..nrows {
            ptr[r + 1] += ptr[r];
        }
        let mut next = ptr.clone();
        let mut col = vec![0; entries.len()];
        let mut pos = vec![0; entries.len()];
        for &(r, c, p) in entries {
            col[next[r]] = c;
            pos[next[r]] = p;
            next[r] += 1;
        }
        Csr {
            ptr,
            col,
            pos,
            val: vec![0.0; entries.len()],
        }
    }
    fn refill(&mut self, a: &[f64]) {
        for (v, &p) in self.val.iter_mut().zip(&self.pos) {
            *v = a[p];
        }
    }
    /// out[r] −= Σ_c row(r)_c x_c for every row, in one pass (one call per block instead of one
    /// per row: the q and v rows have one to three entries, and a call per row cost 7 % of an
    /// ESDIRK547 run on the taut Kevlar case). Rows of up to [`Csr::SHORT_ROW`] entries are
    /// summed in a plain loop; longer rows with four partial sums, so that the additions do not
    /// form one chain. Both sum in the same order as before the one-pass form, so the results
    /// are the same to the bit.
    fn sub_products(&self, out: &mut [f64], x: &[f64]) {
        debug_assert_eq!(out.len() + 1, self.ptr.len());
        for (o, w) in out.iter_mut().zip(self.ptr.windows(2)) {
            let (col, val) = (&self.col[w[0]..w[1]], &self.val[w[0]..w[1]]);
            if col.len() <= Self::SHORT_ROW {
                let mut acc = 0.0;
                for (&c, &v) in col.iter().zip(val) {
                    acc += v * x[c];
                }
                *o -= acc;
                continue;
            }
            let mut acc = [0.0; 4];
            let mut cc = col.chunks_exact(4);
            let mut vc = val.chunks_exact(4);
            for (c, v) in (&mut cc).zip(&mut vc) {
                for l in 0..4 {
                    acc[l] += v[l] * x[c[l]];
                }
            }
            for (&c, &v) in cc.remainder().iter().zip(vc.remainder()) {
                acc[0] += v * x[c];
            }
            *o -= (acc[0] + acc[1]) + (acc[2] + acc[3]);
        }
    }

    /// Rows summed without partial sums by [`Csr::sub_products`].
    const SHORT_ROW: usize = 3;
}

/// A connected block of A_qq with more than one unknown, factored densely.
#[derive(Debug)]
struct QBlock {
    /// Its q indices, ascending.
    idx: Vec<usize>,
    /// (local row, local column, position in A's values).
    entries: Vec<(usize, usize, usize)>,
    /// LU with partial pivoting, row-major k×k (L below the diagonal, unit diagonal implied).
    lu: Vec<f64>,
    piv: Vec<usize>,
}

impl QBlock {
    fn factor(&mut self, a: &[f64]) -> bool {
        let k = self.idx.len();
        self.lu.iter_mut().for_each(|x| *x = 0.0);
        for &(i, j, p) in &self.entries {
            self.lu[i * k + j] += a[p];
        }
        let m = &mut self.lu;
        for col in 0..k {
            let mut p = col;
            for r in col + 1..k {
                if m[r * k + col].abs() > m[p * k + col].abs() {
                    p = r;
                }
            }
            let pivot = m[p * k + col];
            if pivot == 0.0 || !pivot.is_finite() {
                return false;
            }
            if p != col {
                for c in 0..k {
                    m.swap(p * k + c, col * k + c);
                }
            }
            self.piv[col] = p;
            for r in col + 1..k {
                let l = m[r * k + col] / pivot;
                m[r * k + col] = l;
                for c in col + 1..k {
                    m[r * k + c] -= l * m[col * k + c];
                }
            }
        }
        true
    }

    /// w[idx] ← block⁻¹ w[idx].
    #[inline]
    fn solve(&self, w: &mut [f64]) {
        let k = self.idx.len();
        let mut b = [0.0; MAX_QBLOCK];
        for (l, &i) in self.idx.iter().enumerate() {
            b[l] = w[i];
        }
        let m = &self.lu;
        for col in 0..k {
            b.swap(col, self.piv[col]);
            let bc = b[col];
            for r in col + 1..k {
                b[r] -= m[r * k + col] * bc;
            }
        }
        for r in (0..k).rev() {
            let mut s = b[r];
            for c in r + 1..k {
                s -= m[r * k + c] * b[c];
            }
            b[r] = s / m[r * k + r];
        }
        for (l, &i) in self.idx.iter().enumerate() {
            w[i] = b[l];
        }
    }
}

/// The reduced path's state.
struct Reduced {
    nq: usize,
    nv: usize,
    /// nv + nc.
    nr: usize,
    /// The full matrix as diffsol fills it.
    a: FaerSparseMat<f64>,
    par: Par,
    /// Positions of A_vv's diagonal, and its inverse.
    vdiag_pos: Vec<usize>,
    vdiag_inv: Vec<f64>,
    /// Single-unknown components of A_qq: q index, position of the diagonal, inverse.
    qsingle: Vec<usize>,
    qsingle_pos: Vec<usize>,
    qsingle_inv: Vec<f64>,
    /// q index → index into `qsingle`, or NONE.
    qslot: Vec<usize>,
    qblocks: Vec<QBlock>,
    /// A_qv (columns v, rows q), A_va (columns a, rows v), A_Rq, A_Rv, A_RR (rows R local).
    qv: Block,
    va: Block,
    rq: Block,
    rv: Block,
    rr: Block,
    /// P = A_vv⁻¹ A_va, on A_va's pattern.
    p: Vec<f64>,
    /// For the solve, by rows: A_qv (columns v local), [A_Rq A_Rv] (columns as in A, so that
    /// they multiply [z; t]), and P (rows v, columns a local; values scaled by A_vv⁻¹).
    qv_rows: Csr,
    rqv_rows: Csr,
    p_rows: Csr,
    /// Per a column j: W[:, j]'s q pattern, and the multi-unknown A_qq blocks it touches.
    w_ptr: Vec<usize>,
    w_idx: Vec<usize>,
    wb_ptr: Vec<usize>,
    wb_idx: Vec<usize>,
    /// S and its LU.
    s: SparseColMat<usize, f64>,
    symbolic: SymbolicLu<usize>,
    numeric: NumericLu<usize, f64>,
    factor_scratch: MemBuffer,
    solve_scratch: RefCell<MemBuffer>,
    /// Dense accumulators for building S (length nr, nq), kept zero between uses.
    acc_r: Vec<f64>,
    acc_q: Vec<f64>,
    /// Solve work: [z; t] (nq + nv).
    work: RefCell<Vec<f64>>,
    /// The full LU, set up on first need, and whether the current linearisation uses it.
    full: Option<FaerSparseLU<f64>>,
    full_active: bool,
}

/// A [`FaerSparseMat`] presented as a linear operator (for the full-LU fallback).
struct MatOp<'a>(&'a FaerSparseMat<f64>);

impl LaLinearOp for MatOp<'_> {
    type T = f64;
    type V = FaerVec<f64>;
    type M = FaerSparseMat<f64>;
    type C = FaerContext;
    fn nrows(&self) -> usize {
        self.0.nrows()
    }
    fn ncols(&self) -> usize {
        self.0.ncols()
    }
    fn context(&self) -> &FaerContext {
        self.0.context()
    }
    fn matrix_inplace(&self, y: &mut FaerSparseMat<f64>) {
        for m in y.inner_mut().iter_mut() {
            m.val_mut().copy_from_slice(self.0.inner()[0].val());
        }
    }
    fn sparsity(&self) -> Option<SymbolicSparseColMat<usize>> {
        Some(
            self.0.inner()[0]
                .symbolic()
                .to_owned()
                .expect("symbolic copy"),
        )
    }
}

impl Reduced {
    /// Analyses the pattern of `a`; `Err(reason)` if the block structure does not hold.
    fn analyse(a: FaerSparseMat<f64>, l: Layout) -> Result<Reduced, String> {
        let (nq, nv, nc) = (l.nq, l.nv, l.nc);
        let n = l.n();
        let (vo, ao) = (l.v(), l.a());
        let nr = nv + nc;
        let sym = a.inner()[0].symbolic();
        let rows = sym.row_idx();
        let mut qq_entries = Vec::new();
        let (mut qv_entries, mut rqv_entries, mut va_entries) =
            (Vec::new(), Vec::new(), Vec::new());
        let mut vdiag_pos = vec![NONE; nv];
        let (mut qv, mut va, mut rq, mut rv, mut rr) = (
            Block::new(),
            Block::new(),
            Block::new(),
            Block::new(),
            Block::new(),
        );
        for j in 0..n {
            for k in sym.col_range(j) {
                let i = rows[k];
                match (j < vo, j < ao) {
                    // q column
                    (true, _) => {
                        if i < vo {
                            qq_entries.push((i, j, k));
                        } else if i < ao {
                            return Err(format!("A_vq has an entry ({i}, {j})"));
                        } else {
                            rq.push(i - ao, k);
                            rqv_entries.push((i - ao, j, k));
                        }
                    }
                    // v column
                    (false, true) => {
                        if i < vo {
                            qv.push(i, k);
                            qv_entries.push((i, j - vo, k));
                        } else if i < ao {
                            if i != j {
                                return Err(format!("A_vv is not diagonal: entry ({i}, {j})"));
                            }
                            vdiag_pos[i - vo] = k;
                        } else {
                            rv.push(i - ao, k);
                            rqv_entries.push((i - ao, j, k));
                        }
                    }
                    // a or λ column
                    (false, false) => {
                        if i < vo {
                            return Err(format!("A_q(a,λ) has an entry ({i}, {j})"));
                        } else if i < ao {
                            if j >= l.lambda() {
                                return Err(format!("A_vλ has an entry ({i}, {j})"));
                            }
                            va.push(i - vo, k);
                            va_entries.push((i - vo, j - ao, k));
                        } else {
                            rr.push(i - ao, k);
                        }
                    }
                }
            }
            if j < vo {
                rq.end_col();
            } else if j < ao {
                qv.end_col();
                rv.end_col();
            } else {
                if j < l.lambda() {
                    va.end_col();
                }
                rr.end_col();
            }
        }
        if let Some(k) = vdiag_pos.iter().position(|&p| p == NONE) {
            return Err(format!("A_vv has no diagonal entry in row {}", vo + k));
        }

        // Connected components of A_qq.
        let mut parent: Vec<usize> = (0..nq).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        for &(i, j, _) in &qq_entries {
            let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
            if ri != rj {
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); nq];
        for i in 0..nq {
            let r = find(&mut parent, i);
            members[r].push(i);
        }
        let mut qcomp = vec![NONE; nq];
        let mut qblocks = Vec::new();
        let mut qsingle = Vec::new();
        for m in members.into_iter().filter(|m| !m.is_empty()) {
            if m.len() > MAX_QBLOCK {
                return Err(format!(
                    "A_qq has a connected block of {} unknowns (rows {}..), more than {MAX_QBLOCK}",
                    m.len(),
                    m[0]
                ));
            }
            if m.len() == 1 {
                qsingle.push(m[0]);
            } else {
                for &i in &m {
                    qcomp[i] = qblocks.len();
                }
                let k = m.len();
                qblocks.push(QBlock {
                    idx: m,
                    entries: Vec::new(),
                    lu: vec![0.0; k * k],
                    piv: vec![0; k],
                });
            }
        }
        qsingle.sort_unstable();
        let mut single_slot = vec![NONE; nq];
        for (s, &i) in qsingle.iter().enumerate() {
            single_slot[i] = s;
        }
        let mut qsingle_pos = vec![NONE; qsingle.len()];
        for &(i, j, k) in &qq_entries {
            if qcomp[i] == NONE {
                // a single unknown: only its diagonal can be present
                qsingle_pos[single_slot[i]] = k;
                debug_assert_eq!(i, j);
            } else {
                let b = &mut qblocks[qcomp[i]];
                let li = b.idx.binary_search(&i).unwrap();
                let lj = b.idx.binary_search(&j).unwrap();
                b.entries.push((li, lj, k));
            }
        }
        if let Some(s) = qsingle_pos.iter().position(|&p| p == NONE) {
            return Err(format!("A_qq has an empty row {}", qsingle[s]));
        }

        // W's pattern per a column, then S's.
        let mut w_ptr = vec![0];
        let mut w_idx = Vec::new();
        let mut wb_ptr = vec![0];
        let mut wb_idx = Vec::new();
        let mut q_mark = vec![false; nq];
        let mut b_mark = vec![false; qblocks.len()];
        for j in 0..nv {
            let start = w_idx.len();
            let bstart = wb_idx.len();
            for t in va.range(j) {
                let kv = va.row[t];
                for u in qv.range(kv) {
                    let i = qv.row[u];
                    let b = qcomp[i];
                    if b == NONE {
                        if !q_mark[i] {
                            q_mark[i] = true;
                            w_idx.push(i);
                        }
                    } else if !b_mark[b] {
                        b_mark[b] = true;
                        wb_idx.push(b);
                        for &i in &qblocks[b].idx {
                            if !q_mark[i] {
                                q_mark[i] = true;
                                w_idx.push(i);
                            }
                        }
                    }
                }
            }
            for &i in &w_idx[start..] {
                q_mark[i] = false;
            }
            for &b in &wb_idx[bstart..] {
                b_mark[b] = false;
            }
            w_idx[start..].sort_unstable();
            w_ptr.push(w_idx.len());
            wb_ptr.push(wb_idx.len());
        }
        let mut s_ptr = vec![0];
        let mut s_rows = Vec::new();
        let mut r_mark = vec![false; nr];
        for j in 0..nr {
            let start = s_rows.len();
            let mut add = |r: usize, s_rows: &mut Vec<usize>| {
                if !r_mark[r] {
                    r_mark[r] = true;
                    s_rows.push(r);
                }
            };
            for t in rr.range(j) {
                add(rr.row[t], &mut s_rows);
            }
            if j < nv {
                for t in va.range(j) {
                    for u in rv.range(va.row[t]) {
                        add(rv.row[u], &mut s_rows);
                    }
                }
                for &i in &w_idx[w_ptr[j]..w_ptr[j + 1]] {
                    for u in rq.range(i) {
                        add(rq.row[u], &mut s_rows);
                    }
                }
            }
            for &r in &s_rows[start..] {
                r_mark[r] = false;
            }
            s_rows[start..].sort_unstable();
            s_ptr.push(s_rows.len());
        }
        let nnz = s_rows.len();
        let s_sym = SymbolicSparseColMat::new_checked(nr, nr, s_ptr, None, s_rows);
        let s = SparseColMat::new(s_sym, vec![0.0; nnz]);
        let symbolic = factorize_symbolic_lu(s.symbolic(), Default::default())
            .map_err(|e| format!("symbolic LU of the reduced system: {e:?}"))?;
        let par = a.context().par;
        let factor_scratch =
            MemBuffer::new(symbolic.factorize_numeric_lu_scratch::<f64>(par, Default::default()));
        let solve_scratch = RefCell::new(MemBuffer::new(
            symbolic.solve_in_place_scratch::<f64>(1, par),
        ));
        let nsingle = qsingle.len();
        let nva = va.row.len();
        Ok(Reduced {
            nq,
            nv,
            nr,
            a,
            par,
            vdiag_pos,
            vdiag_inv: vec![0.0; nv],
            qsingle,
            qsingle_pos,
            qsingle_inv: vec![0.0; nsingle],
            qslot: single_slot,
            qblocks,
            qv,
            va,
            rq,
            rv,
            rr,
            p: vec![0.0; nva],
            qv_rows: Csr::from_entries(nq, &qv_entries),
            rqv_rows: Csr::from_entries(nr, &rqv_entries),
            p_rows: Csr::from_entries(nv, &va_entries),
            w_ptr,
            w_idx,
            wb_ptr,
            wb_idx,
            s,
            symbolic,
            numeric: NumericLu::new(),
            factor_scratch,
            solve_scratch,
            acc_r: vec![0.0; nr],
            acc_q: vec![0.0; nq],
            work: RefCell::new(vec![0.0; nq + nv]),
            full: None,
            full_active: false,
        })
    }

    /// Refills the blocks from `self.a` and factors; false on a zero pivot or a failed
    /// factorisation of S.
    fn factor(&mut self) -> bool {
        let av = self.a.inner()[0].val();
        for (inv, &p) in self.vdiag_inv.iter_mut().zip(&self.vdiag_pos) {
            let d = av[p];
            if d == 0.0 || !d.is_finite() {
                return false;
            }
            *inv = 1.0 / d;
        }
        for (inv, &p) in self.qsingle_inv.iter_mut().zip(&self.qsingle_pos) {
            let d = av[p];
            if d == 0.0 || !d.is_finite() {
                return false;
            }
            *inv = 1.0 / d;
        }
        for b in &mut self.qblocks {
            if !b.factor(av) {
                return false;
            }
        }
        for blk in [
            &mut self.qv,
            &mut self.va,
            &mut self.rq,
            &mut self.rv,
            &mut self.rr,
        ] {
            blk.refill(av);
        }
        for j in 0..self.nv {
            for t in self.va.range(j) {
                self.p[t] = self.va.val[t] * self.vdiag_inv[self.va.row[t]];
            }
        }
        self.qv_rows.refill(av);
        self.rqv_rows.refill(av);
        self.p_rows.refill(av);
        for k in 0..self.nv {
            let d = self.vdiag_inv[k];
            for u in self.p_rows.ptr[k]..self.p_rows.ptr[k + 1] {
                self.p_rows.val[u] *= d;
            }
        }
        // S, column by column.
        let (s_sym, s_val) = self.s.parts_mut();
        let s_ptr = s_sym.col_ptr();
        let s_rows = s_sym.row_idx();
        let acc = &mut self.acc_r;
        let wq = &mut self.acc_q;
        for j in 0..self.nr {
            for t in self.rr.range(j) {
                acc[self.rr.row[t]] += self.rr.val[t];
            }
            if j < self.nv {
                for t in self.va.range(j) {
                    let kv = self.va.row[t];
                    let pk = self.p[t];
                    for u in self.qv.range(kv) {
                        wq[self.qv.row[u]] += self.qv.val[u] * pk;
                    }
                    for u in self.rv.range(kv) {
                        acc[self.rv.row[u]] -= self.rv.val[u] * pk;
                    }
                }
                let w = &self.w_idx[self.w_ptr[j]..self.w_ptr[j + 1]];
                for &i in w {
                    let s = self.qslot[i];
                    if s != NONE {
                        wq[i] *= self.qsingle_inv[s];
                    }
                }
                for &b in &self.wb_idx[self.wb_ptr[j]..self.wb_ptr[j + 1]] {
                    self.qblocks[b].solve(wq);
                }
                for &i in w {
                    let wi = wq[i];
                    wq[i] = 0.0;
                    if wi != 0.0 {
                        for u in self.rq.range(i) {
                            acc[self.rq.row[u]] += self.rq.val[u] * wi;
                        }
                    }
                }
            }
            for s in s_ptr[j]..s_ptr[j + 1] {
                let r = s_rows[s];
                s_val[s] = acc[r];
                acc[r] = 0.0;
            }
        }
        self.symbolic
            .factorize_numeric_lu(
                &mut self.numeric,
                self.s.rb(),
                self.par,
                MemStack::new(&mut self.factor_scratch),
                Default::default(),
            )
            .is_ok()
    }

    /// w ← A_qq⁻¹ w.
    #[inline]
    fn qsolve(&self, w: &mut [f64]) {
        for (&i, &inv) in self.qsingle.iter().zip(&self.qsingle_inv) {
            w[i] *= inv;
        }
        for b in &self.qblocks {
            b.solve(w);
        }
    }

    /// y ← A⁻¹ y for one column.
    fn solve(&self, y: &mut [f64]) {
        let (nq, nv) = (self.nq, self.nv);
        let mut zt = self.work.borrow_mut();
        let (yq, rest) = y.split_at_mut(nq);
        let (yv, yr) = rest.split_at_mut(nv);
        // t = A_vv⁻¹ r_v; z = A_qq⁻¹ (r_q − A_qv t)
        {
            let (z, t) = zt.split_at_mut(nq);
            for ((tk, &rv), &d) in t.iter_mut().zip(yv.iter()).zip(&self.vdiag_inv) {
                *tk = rv * d;
            }
            z.copy_from_slice(yq);
            self.qv_rows.sub_products(z, t);
            self.qsolve(z);
        }
        // r̃_R = r_R − [A_Rq A_Rv] [z; t]
        self.rqv_rows.sub_products(yr, &zt);
        // S x_R = r̃_R
        {
            let lu = LuRef::new_unchecked(&self.symbolic, &self.numeric);
            let mut scratch = self.solve_scratch.borrow_mut();
            let rhs = MatMut::from_column_major_slice_mut(yr, self.nr, 1);
            lu.solve_in_place_with_conj(Conj::No, rhs, self.par, MemStack::new(&mut scratch));
        }
        // δv = t − P δa
        let t = &zt[nq..];
        yv.copy_from_slice(t);
        self.p_rows.sub_products(yv, yr);
        // δq = A_qq⁻¹ (r_q − A_qv δv)
        self.qv_rows.sub_products(yq, yv);
        self.qsolve(yq);
    }

    fn factor_full(&mut self) {
        let op = MatOp(&self.a);
        let full = self.full.get_or_insert_with(|| {
            let mut lu = FaerSparseLU::default();
            lu.set_sparsity(&op);
            lu
        });
        full.set_linearisation(&op);
    }
}

impl LaLinearSolver<FaerSparseMat<f64>> for ReducedLu {
    fn set_sparsity<
        C: LaLinearOp<T = f64, V = FaerVec<f64>, M = FaerSparseMat<f64>, C = FaerContext>,
    >(
        &mut self,
        op: &C,
    ) {
        let layout = LAYOUT.with(|l| l.get());
        let n = op.nrows();
        let why = match layout {
            None => Some("no layout announced".to_string()),
            Some(l) if !l.constrained => Some("unconstrained layout".into()),
            Some(l) if l.n() != n || op.ncols() != n => Some(format!(
                "matrix is {n}×{}, layout n = {}",
                op.ncols(),
                l.n()
            )),
            Some(_) if diffsol::Context::nbatch(op.context()) != 1 => Some("batched matrix".into()),
            Some(_) => None,
        };
        let reduced = match (why, layout) {
            (None, Some(l)) => {
                let a = FaerSparseMat::new_from_sparsity(n, n, op.sparsity(), *op.context());
                Reduced::analyse(a, l)
            }
            (Some(why), _) => Err(why),
            (None, None) => unreachable!(),
        };
        self.mode = match reduced {
            Ok(r) => {
                count(|s| s.reduced_setups += 1);
                Mode::Reduced(Box::new(r))
            }
            Err(why) => {
                count(|s| s.full_setups += 1);
                let mut lu = FaerSparseLU::default();
                lu.set_sparsity(op);
                Mode::Full(Box::new(lu), why)
            }
        };
    }

    fn set_linearisation<
        C: LaLinearOp<T = f64, V = FaerVec<f64>, M = FaerSparseMat<f64>, C = FaerContext>,
    >(
        &mut self,
        op: &C,
    ) {
        match &mut self.mode {
            Mode::Unset => panic!("ReducedLu: set_linearisation before set_sparsity"),
            Mode::Full(lu, _) => {
                count(|s| s.full_factorisations += 1);
                lu.set_linearisation(op);
            }
            Mode::Reduced(r) => {
                op.matrix_inplace(&mut r.a);
                if r.factor() {
                    count(|s| s.reduced_factorisations += 1);
                    r.full_active = false;
                } else {
                    count(|s| {
                        s.full_factorisations += 1;
                        s.numeric_fallbacks += 1;
                    });
                    // leave the accumulators zero for the next attempt
                    r.acc_r.iter_mut().for_each(|x| *x = 0.0);
                    r.acc_q.iter_mut().for_each(|x| *x = 0.0);
                    r.factor_full();
                    r.full_active = true;
                }
            }
        }
    }

    fn solve_in_place(&self, x: &mut FaerVec<f64>) -> Result<(), LaError> {
        match &self.mode {
            Mode::Unset => Err(LaError::Other("ReducedLu: not set up".into())),
            Mode::Full(lu, _) => lu.solve_in_place(x),
            Mode::Reduced(r) if r.full_active => r.full.as_ref().unwrap().solve_in_place(x),
            Mode::Reduced(r) => {
                let data = x.inner_mut();
                if data.nrows() != r.a.nrows() {
                    return Err(LaError::Other(format!(
                        "ReducedLu: vector of length {} for a {}×{} matrix",
                        data.nrows(),
                        r.a.nrows(),
                        r.a.nrows()
                    )));
                }
                for c in 0..data.ncols() {
                    let col = data
                        .col_mut(c)
                        .try_as_col_major_mut()
                        .expect("an owned faer column is contiguous")
                        .as_slice_mut();
                    r.solve(col);
                }
                Ok(())
            }
        }
    }

    fn solve_transpose_in_place(&self, x: &mut FaerVec<f64>) -> Result<(), LaError> {
        match &self.mode {
            Mode::Unset => Err(LaError::Other("ReducedLu: not set up".into())),
            Mode::Full(lu, _) => lu.solve_transpose_in_place(x),
            Mode::Reduced(r) if r.full_active => {
                r.full.as_ref().unwrap().solve_transpose_in_place(x)
            }
            Mode::Reduced(_) => Err(LaError::Other(
                "ReducedLu: transpose solves are not implemented on the reduced path \
                 (diffsol uses them for adjoint sensitivities only)"
                    .into(),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dae::TetherDae;
    use crate::integrate::{implicit, SolveOptions};
    use diffsol::VectorCommon;
    use faer::sparse::Triplet;
    use std::ops::ControlFlow;

    fn dae_and_options(file: &str) -> (TetherDae, SolveOptions) {
        let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .join("models")
            .join(file);
        let config = crate::scenario::load_with(&path, &Default::default()).unwrap();
        let dae = TetherDae::from_config(&config).unwrap();
        (dae, SolveOptions::from_config(&config))
    }

    /// A = M − c·J from diffsol's triplets, as a FaerSparseMat.
    fn newton_matrix(m: &implicit::DiffsolMatrices, c: f64, n: usize) -> FaerSparseMat<f64> {
        let mut t: Vec<Triplet<usize, usize, f64>> = m
            .mass
            .iter()
            .map(|&(i, j, v)| Triplet::new(i, j, v))
            .collect();
        t.extend(
            m.jacobian
                .iter()
                .map(|&(i, j, v)| Triplet::new(i, j, -c * v)),
        );
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &t).unwrap();
        let sym = a.symbolic().to_owned().unwrap();
        let mut out = FaerSparseMat::new_from_sparsity(n, n, Some(sym), FaerContext::default());
        out.inner_mut()[0].val_mut().copy_from_slice(a.val());
        out
    }

    fn vec_of(x: &[f64]) -> FaerVec<f64> {
        let mut v = diffsol::Vector::zeros(x.len(), FaerContext::default());
        let s: &mut FaerVec<f64> = &mut v;
        s.inner_mut()
            .col_mut(0)
            .try_as_col_major_mut()
            .unwrap()
            .as_slice_mut()
            .copy_from_slice(x);
        v
    }

    fn slice_of(v: &FaerVec<f64>) -> Vec<f64> {
        v.inner().col(0).iter().copied().collect()
    }

    /// max |x − y| / max |y| over each of the blocks q, v, a, λ.
    fn block_errors(x: &[f64], y: &[f64], l: Layout) -> [f64; 4] {
        let ranges = [0..l.v(), l.v()..l.a(), l.a()..l.lambda(), l.lambda()..l.n()];
        ranges.map(|r| {
            let d = r.clone().map(|i| (x[i] - y[i]).abs()).fold(0.0, f64::max);
            let s = r.map(|i| y[i].abs()).fold(0.0, f64::max);
            d / s
        })
    }

    #[test]
    fn reduced_solves_match_dense_and_full_sparse_lu_on_real_newton_matrices() {
        let cases = [
            ("paper-single-tether.toml", 30),
            ("paper-sub-tether.toml", 30),
            ("kevlar-taut-rotating.toml", 20),
        ];
        let mut worst: f64 = 0.0;
        for (file, steps) in cases {
            let (dae, options) = dae_and_options(file);
            let l = dae.layout;
            assert!(l.constrained);
            let n = l.n();
            for steps in [0, steps] {
                let m = implicit::diffsol_matrices(&dae, &options, steps).unwrap();
                for c in [1e-5, 1e-3, 1e-1] {
                    let a = newton_matrix(&m, c, n);
                    let op = MatOp(&a);
                    let _g = LayoutGuard::new(Some(l));
                    let mut red = ReducedLu::default();
                    red.set_sparsity(&op);
                    assert!(red.is_reduced(), "{file}: {:?}", red.fallback_reason());
                    // the quaternion blocks, found from the pattern
                    assert_eq!(
                        red.qblock_sizes().unwrap(),
                        vec![4; dae.system.bodies.len()],
                        "{file}"
                    );
                    red.set_linearisation(&op);
                    let mut full = FaerSparseLU::<f64>::default();
                    full.set_sparsity(&op);
                    full.set_linearisation(&op);
                    let dense = {
                        let mut d = nalgebra::DMatrix::<f64>::zeros(n, n);
                        let (idx, val) = a.triplet_iter();
                        for ((i, j), v) in idx.zip(val) {
                            d[(i, j)] += v;
                        }
                        d
                    };
                    let dense_lu = dense.clone().lu();
                    // a deterministic pseudo-random right-hand side
                    let mut seed = 0x2545_f491_4f6c_dd1du64;
                    let b: Vec<f64> = (0..n)
                        .map(|_| {
                            seed ^= seed << 13;
                            seed ^= seed >> 7;
                            seed ^= seed << 17;
                            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
                        })
                        .collect();
                    let mut xr = vec_of(&b);
                    red.solve_in_place(&mut xr).unwrap();
                    let xr = slice_of(&xr);
                    let mut xf = vec_of(&b);
                    full.solve_in_place(&mut xf).unwrap();
                    let xf = slice_of(&xf);
                    let xd: Vec<f64> = dense_lu
                        .solve(&nalgebra::DVector::from_vec(b.clone()))
                        .unwrap()
                        .iter()
                        .copied()
                        .collect();
                    // backward error ‖A x − b‖∞ / (‖A‖∞ ‖x‖∞ + ‖b‖∞)
                    let backward = |x: &[f64]| {
                        let r = &dense * nalgebra::DVector::from_column_slice(x)
                            - nalgebra::DVector::from_column_slice(&b);
                        let anorm = (0..n)
                            .map(|i| dense.row(i).iter().map(|v| v.abs()).sum::<f64>())
                            .fold(0.0, f64::max);
                        r.amax() / (anorm * x.iter().fold(0.0f64, |m, v| m.max(v.abs())) + 0.5)
                    };
                    let e_rd = block_errors(&xr, &xd, l);
                    let e_fd = block_errors(&xf, &xd, l);
                    let e_rf = block_errors(&xr, &xf, l);
                    eprintln!(
                        "{file} step {steps} c {c:e}: reduced vs dense {:.1e} {:.1e} {:.1e} {:.1e}, \
                         full vs dense {:.1e} {:.1e} {:.1e} {:.1e}, reduced vs full {:.1e} {:.1e} {:.1e} {:.1e}; \
                         backward error reduced {:.1e} full {:.1e} dense {:.1e}",
                        e_rd[0], e_rd[1], e_rd[2], e_rd[3], e_fd[0], e_fd[1], e_fd[2], e_fd[3],
                        e_rf[0], e_rf[1], e_rf[2], e_rf[3],
                        backward(&xr), backward(&xf), backward(&xd)
                    );
                    for e in e_rd.iter().chain(&e_rf) {
                        worst = worst.max(*e);
                    }
                    if c == 1e-3 {
                        eprintln!(
                            "{file}: n {n}, nnz(A) {}, reduced (size, nnz S, nnz [A_Rq A_Rv]) {:?}",
                            a.inner()[0].val().len(),
                            red.reduced_size().unwrap()
                        );
                    }
                    assert!(
                        backward(&xr) < 1e-14,
                        "{file}: backward error {}",
                        backward(&xr)
                    );
                }
            }
        }
        assert!(worst < 1e-10, "worst block-relative difference {worst:e}");
    }

    #[test]
    fn without_a_layout_or_on_a_different_size_it_delegates() {
        let (dae, options) = dae_and_options("paper-single-tether.toml");
        let m = implicit::diffsol_matrices(&dae, &options, 0).unwrap();
        let a = newton_matrix(&m, 1e-3, dae.n());
        let op = MatOp(&a);
        let mut lu = ReducedLu::default();
        lu.set_sparsity(&op);
        assert!(!lu.is_reduced());
        let mut other = dae.layout;
        other.nc += 1;
        let _g = LayoutGuard::new(Some(other));
        lu.set_sparsity(&op);
        assert!(lu.fallback_reason().unwrap().contains("layout n"));
    }

    #[test]
    fn a_non_diagonal_vv_block_is_detected_and_delegated() {
        let (dae, options) = dae_and_options("paper-single-tether.toml");
        let l = dae.layout;
        let mut m = implicit::diffsol_matrices(&dae, &options, 0).unwrap();
        m.jacobian.push((l.v(), l.v() + 1, 1.0));
        let a = newton_matrix(&m, 1e-3, l.n());
        let op = MatOp(&a);
        let _g = LayoutGuard::new(Some(l));
        let mut lu = ReducedLu::default();
        lu.set_sparsity(&op);
        assert!(
            lu.fallback_reason().unwrap().contains("A_vv"),
            "{:?}",
            lu.fallback_reason()
        );
    }

    #[test]
    fn full_runs_agree_with_the_full_sparse_lu_to_round_off() {
        use crate::config::IntegratorKind;
        let (dae, mut options) = dae_and_options("kevlar-taut-rotating.toml");
        // The settings this was measured with (independent of the file's recommendation).
        options.rtol = 1e-5;
        options.atol_position = 1e-7;
        options.atol_velocity = 1e-5;
        options.max_order = Some(2);
        options.t_end = 0.05;
        options.output_interval = 0.01;
        let times = options.output_times();
        for method in [IntegratorKind::Esdirk34, IntegratorKind::Bdf] {
            let run = |reduced: bool| {
                let tuning = implicit::ImplicitTuning {
                    reduced_lu: reduced,
                    ..implicit::ImplicitTuning::for_dae(&dae)
                };
                reset_stats();
                let mut samples = Vec::new();
                let counters = implicit::integrate_tuned(
                    &dae,
                    method,
                    &options,
                    &tuning,
                    &times,
                    &mut |_, y| samples.push(y[..dae.layout.n_differential()].to_vec()),
                    &mut |_| ControlFlow::Continue(()),
                )
                .unwrap();
                (counters, samples, stats())
            };
            let (c_full, y_full, s_full) = run(false);
            let (c_red, y_red, s_red) = run(true);
            eprintln!("{method:?}: reduced {s_red:?}, full {s_full:?}");
            assert_eq!(s_full.reduced_factorisations, 0);
            assert!(
                s_red.reduced_factorisations > 0 && s_red.numeric_fallbacks == 0,
                "{s_red:?}"
            );
            assert_eq!(c_full.steps, c_red.steps, "{method:?}");
            let scale = y_full.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
            let diff = y_full
                .iter()
                .flatten()
                .zip(y_red.iter().flatten())
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(diff <= 1e-10 * scale, "{method:?}: {diff:e} of {scale:e}");
        }
    }
}
