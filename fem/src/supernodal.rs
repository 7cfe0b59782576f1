//! A single-precision supernodal factor (Cholesky L Lᵀ, or L D Lᵀ with
//! unit L) copied out of faer's storage into the layout of a one-column
//! solve, and that solve.
//!
//! A one-column solve reads every value of the factor twice (forward and
//! backward) and does two flops with each: it is bound by the bytes it
//! reads, so the layout stores only what the solve uses.
//! - faer stores each supernode's diagonal block as a full square; the
//!   solve reads its strict lower triangle, packed here column by column
//!   (on the colon's EP factor the upper halves are 12 % of the values).
//!   The diagonal goes into one vector of the whole factor.
//! - A row below a supernode's diagonal block whose entries are all
//!   negligible is dropped from that supernode: every term it contributes
//!   to a solve is smaller than `drop` times the size of the row's own
//!   unknown (|L_rj| < drop·L_rr for L Lᵀ, |L_rj|·√|D_j| < drop·√|D_r| for
//!   L D Lᵀ, both unchanged by a diagonal scaling of the matrix). The factor
//!   of a well-conditioned matrix decays away from the diagonal: with drop
//!   1e-8, below single precision's rounding of 6e-8, the EP factors of the
//!   colon lose 15 % (SMC) and 23 % (ICC) of their values. Drop 0 keeps
//!   every row, and the solve is faer's arithmetic, bit for bit.

use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;

/// The packed factor. Supernode s owns columns `begin[s]..begin[s + 1]`
/// (of the permuted matrix), the kept rows `rows[row_ptr[s]..row_ptr[s+1]]`
/// below them, and `vals[val_ptr[s]..val_ptr[s + 1]]`: its strict lower
/// triangle column by column, then the rows below, column by column.
#[derive(Debug, Default, Clone)]
pub(crate) struct Packed {
    /// x[k] = b[fwd[k]]; b[i] = x[inv[i]] (empty: no permutation).
    fwd: Vec<u32>,
    inv: Vec<u32>,
    begin: Vec<u32>,
    /// Every supernode, in order (the one-thread solve's sweep).
    all: Vec<u32>,
    row_ptr: Vec<usize>,
    rows: Vec<u32>,
    val_ptr: Vec<usize>,
    vals: Vals,
    /// L_jj (Cholesky) or D_j (LDLᵀ), by permuted column.
    diag: Vec<f32>,
    /// Values faer stores that are not kept here (upper halves of the
    /// diagonal blocks, dropped rows).
    pub(crate) left_out: usize,
    /// The plan of a solve on two threads.
    pub(crate) split: Option<Split>,
}

/// Supernodes for a solve on two threads: two sets of whole subtrees of
/// the elimination tree (each thread's in ascending order), and the rest,
/// their ancestors (ascending).
#[derive(Debug, Default, Clone)]
pub(crate) struct Split {
    parts: [Vec<u32>; 2],
    rest: Vec<u32>,
    /// Whether each column belongs to the rest.
    rest_col: Vec<bool>,
}

/// How the values below the diagonal are stored: single precision, or
/// bfloat16 (single precision's exponent, 8 bits of mantissa: half the
/// bytes, a relative rounding of 4e-3) for a factor that only
/// preconditions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Storage {
    F32,
    Bf16,
}

#[derive(Debug, Clone)]
enum Vals {
    F32(Vec<f32>),
    Bf16(Vec<Bf16>),
}

impl Default for Vals {
    fn default() -> Vals {
        Vals::F32(Vec::new())
    }
}

impl Vals {
    fn len(&self) -> usize {
        match self {
            Vals::F32(v) => v.len(),
            Vals::Bf16(v) => v.len(),
        }
    }

    fn extend(&mut self, it: impl Iterator<Item = f32>) {
        match self {
            Vals::F32(v) => v.extend(it),
            Vals::Bf16(v) => v.extend(it.map(Bf16::from)),
        }
    }
}

/// A bfloat16: the upper half of an f32.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(transparent)]
struct Bf16(u16);

impl From<f32> for Bf16 {
    /// Rounded to nearest, ties to even.
    fn from(x: f32) -> Bf16 {
        let b = x.to_bits();
        Bf16((b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16)
    }
}

/// A stored value, read as an f32.
trait Val: Copy {
    fn f(self) -> f32;
}

impl Val for f32 {
    #[inline(always)]
    fn f(self) -> f32 {
        self
    }
}

impl Val for Bf16 {
    #[inline(always)]
    fn f(self) -> f32 {
        f32::from_bits((self.0 as u32) << 16)
    }
}

impl Packed {
    /// Pack faer's supernodal `values` (of `sym`, with fill-reducing
    /// permutation `perm`) into `self`, reusing its memory.
    pub(crate) fn pack<const LDLT: bool>(
        &mut self,
        sym: &SymbolicSupernodalCholesky<usize>,
        perm: Option<PermRef<'_, usize>>,
        values: &[f32],
        drop: f32,
        two_threads: bool,
        storage: Storage,
    ) {
        let (begin, end) = (sym.supernode_begin(), sym.supernode_end());
        let (rptr, vptr, rows) = (
            sym.col_ptr_for_row_idx(),
            sym.col_ptr_for_val(),
            sym.row_idx(),
        );
        let n = end.last().copied().unwrap_or(0);
        self.fwd.clear();
        self.inv.clear();
        if let Some(p) = perm {
            let (f, i) = p.arrays();
            self.fwd.extend(f.iter().map(|&k| k as u32));
            self.inv.extend(i.iter().map(|&k| k as u32));
        }
        self.diag.clear();
        self.diag.resize(n, 0.0);
        for s in 0..begin.len() {
            let (c0, nc) = (begin[s], end[s] - begin[s]);
            let ld = nc + rptr[s + 1] - rptr[s];
            let l = &values[vptr[s]..vptr[s + 1]];
            for j in 0..nc {
                self.diag[c0 + j] = l[j * ld + j];
            }
        }
        // the size by which a row's terms are measured: L_rr, or √|D_r|
        let scale = |d: f32| if LDLT { d.abs().sqrt() } else { d.abs() };
        let (mut kept, mut out) = (Vec::new(), 0usize);
        self.begin.clear();
        self.row_ptr.clear();
        self.rows.clear();
        self.val_ptr.clear();
        // at most what faer stores (growing by doubling would copy it);
        // the memory of the last packing is reused
        self.rows.reserve(rows.len());
        let mut vals = std::mem::take(&mut self.vals);
        match (&mut vals, storage) {
            (Vals::F32(v), Storage::F32) => v.clear(),
            (Vals::Bf16(v), Storage::Bf16) => v.clear(),
            (_, Storage::F32) => vals = Vals::F32(Vec::new()),
            (_, Storage::Bf16) => vals = Vals::Bf16(Vec::new()),
        }
        match &mut vals {
            Vals::F32(v) => v.reserve(values.len()),
            Vals::Bf16(v) => v.reserve(values.len()),
        }
        self.row_ptr.push(0);
        self.val_ptr.push(0);
        for s in 0..begin.len() {
            let (c0, nc) = (begin[s], end[s] - begin[s]);
            let pattern = &rows[rptr[s]..rptr[s + 1]];
            let ld = nc + pattern.len();
            let l = &values[vptr[s]..vptr[s + 1]];
            // row r's equation is L_rr y_r = b_r − Σ L_rj y_j (Cholesky)
            // or y_r = b_r − Σ L_rj y_j (unit L, y of the size of √|D|):
            // a term is weighed against the row's own, y's taken alike
            let weight = |j: usize| {
                if LDLT {
                    self.diag[c0 + j].abs().sqrt()
                } else {
                    1.0
                }
            };
            kept.clear();
            for (r, &row) in pattern.iter().enumerate() {
                let bound = drop * scale(self.diag[row]);
                let big = (0..nc).any(|j| l[j * ld + nc + r].abs() * weight(j) >= bound);
                if big || bound == 0.0 {
                    kept.push(r);
                }
            }
            out += nc * (nc - 1) / 2 + nc * (pattern.len() - kept.len());
            self.begin.push(c0 as u32);
            self.rows.extend(kept.iter().map(|&r| pattern[r] as u32));
            self.row_ptr.push(self.rows.len());
            for j in 0..nc {
                vals.extend(l[j * ld + j + 1..j * ld + nc].iter().copied());
            }
            for j in 0..nc {
                let col = &l[j * ld + nc..(j + 1) * ld];
                if kept.len() == col.len() {
                    vals.extend(col.iter().copied());
                } else {
                    vals.extend(kept.iter().map(|&r| col[r]));
                }
            }
            self.val_ptr.push(vals.len());
        }
        self.vals = vals;
        self.begin.push(n as u32);
        self.all = (0..begin.len() as u32).collect();
        self.left_out = out;
        self.split = if two_threads {
            self.plan_split(sym)
        } else {
            None
        };
    }

    /// Split the supernodes for two threads: whole subtrees of the
    /// elimination tree in two sets of about equal work, and the rest
    /// (their ancestors), which one thread does. Starting from the roots,
    /// the subtree with the most work is replaced by its children (its root
    /// joining the rest) for as long as that may help; the subtrees are
    /// dealt to the two threads largest first, each to the one with less,
    /// and the best cut seen (the rest's work plus the larger thread's) is
    /// kept. None when it would not gain a tenth.
    fn plan_split(&self, sym: &SymbolicSupernodalCholesky<usize>) -> Option<Split> {
        let ns = self.begin.len() - 1;
        let n = self.diag.len();
        let (rptr, rows) = (sym.col_ptr_for_row_idx(), sym.row_idx());
        let mut sn_of = vec![0u32; n];
        for s in 0..ns {
            sn_of[self.cols(s)].iter_mut().for_each(|v| *v = s as u32);
        }
        // a supernode's parent: the one holding its first row below
        let parent: Vec<Option<usize>> = (0..ns)
            .map(|s| {
                rows[rptr[s]..rptr[s + 1]]
                    .first()
                    .map(|&r| sn_of[r] as usize)
            })
            .collect();
        let work: Vec<f64> = (0..ns)
            .map(|s| (self.val_ptr[s + 1] - self.val_ptr[s]) as f64 + 8.0)
            .collect();
        let mut sub = work.clone();
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); ns];
        for s in 0..ns {
            if let Some(p) = parent[s] {
                if p <= s {
                    return None;
                }
                sub[p] += sub[s];
                children[p].push(s);
            }
        }
        let total: f64 = work.iter().sum();
        let makespan = |cut: &[usize]| {
            let mut c: Vec<f64> = cut.iter().map(|&s| sub[s]).collect();
            c.sort_by(|a, b| b.total_cmp(a));
            let mut bins = [0.0f64; 2];
            for w in c {
                let k = if bins[0] <= bins[1] { 0 } else { 1 };
                bins[k] += w;
            }
            bins[0].max(bins[1])
        };
        let mut cut: Vec<usize> = (0..ns).filter(|&s| parent[s].is_none()).collect();
        let mut rest_work = 0.0;
        let mut best = (total, Vec::new());
        for _ in 0..1024 {
            let cost = rest_work + makespan(&cut);
            if cost < best.0 {
                best = (cost, cut.clone());
            }
            let Some((k, _)) = cut
                .iter()
                .enumerate()
                .filter(|(_, &s)| !children[s].is_empty())
                .max_by(|a, b| sub[*a.1].total_cmp(&sub[*b.1]))
            else {
                break;
            };
            let s = cut.swap_remove(k);
            rest_work += work[s];
            cut.extend(&children[s]);
            if rest_work > best.0 {
                break;
            }
        }
        if best.0 > 0.9 * total {
            return None;
        }
        let mut cut = best.1;
        cut.sort_by(|a, b| sub[*b].total_cmp(&sub[*a]));
        let (mut parts, mut load) = ([Vec::new(), Vec::new()], [0.0f64; 2]);
        for s in cut {
            let k = if load[0] <= load[1] { 0 } else { 1 };
            load[k] += sub[s];
            parts[k].push(s);
        }
        let mut in_part = vec![false; ns];
        let parts = parts.map(|roots| {
            let mut v: Vec<u32> = Vec::new();
            let mut stack = roots;
            while let Some(s) = stack.pop() {
                v.push(s as u32);
                stack.extend(&children[s]);
            }
            v.sort_unstable();
            v.iter().for_each(|&s| in_part[s as usize] = true);
            v
        });
        let rest: Vec<u32> = (0..ns as u32).filter(|&s| !in_part[s as usize]).collect();
        let mut rest_col = vec![false; n];
        for &s in &rest {
            rest_col[self.cols(s as usize)]
                .iter_mut()
                .for_each(|v| *v = true);
        }
        Some(Split {
            parts,
            rest,
            rest_col,
        })
    }

    /// Bytes held.
    pub(crate) fn bytes(&self) -> usize {
        4 * (self.fwd.len() + self.inv.len() + self.begin.len() + self.rows.len())
            + 4 * self.diag.len()
            + match &self.vals {
                Vals::F32(v) => 4 * v.len(),
                Vals::Bf16(v) => 2 * v.len(),
            }
            + 8 * (self.row_ptr.len() + self.val_ptr.len())
    }

    /// Solve A x = b in place: b is rounded to single precision, solved,
    /// and widened back. With a plan from [`Packed::plan_split`] the solve
    /// runs on two threads (other bits than the one-thread solve's, the
    /// same on every run). The same code is compiled twice on x86-64, once
    /// for AVX2 (picked at run time when the processor has it): the
    /// arithmetic and its order are the same in both, so are the results,
    /// bit for bit.
    pub(crate) fn solve<const LDLT: bool>(&self, b: &mut [f64]) {
        let mut x: Vec<f32> = if self.fwd.is_empty() {
            b.iter().map(|&q| q as f32).collect()
        } else {
            self.fwd.iter().map(|&f| b[f as usize] as f32).collect()
        };
        match &self.split {
            Some(split) => self.solve_split::<LDLT>(split, &mut x),
            None => {
                self.forward::<LDLT>(&self.all, &mut x);
                if LDLT {
                    x.iter_mut().zip(&self.diag).for_each(|(x, d)| *x /= d);
                }
                self.backward::<LDLT>(&self.all, &mut x);
            }
        }
        if self.inv.is_empty() {
            b.iter_mut().zip(&x).for_each(|(bi, &v)| *bi = v as f64);
        } else {
            self.inv
                .iter()
                .zip(b.iter_mut())
                .for_each(|(&k, bi)| *bi = x[k as usize] as f64);
        }
    }

    /// The solve on two threads. Forward, each thread sweeps its subtrees
    /// on its own copy of x: their updates to the columns of the rest (their
    /// ancestors) are summed into x after both, and the rest is swept last.
    /// Backward, the rest first, then each thread its subtrees, which read
    /// only their ancestors' values.
    fn solve_split<const LDLT: bool>(&self, split: &Split, x: &mut [f32]) {
        let own = |part: &[u32], x: &[f32]| {
            let mut c = vec![0.0f32; x.len()];
            for &s in part {
                let cols = self.cols(s as usize);
                c[cols.clone()].copy_from_slice(&x[cols]);
            }
            c
        };
        let (c0, c1) = rayon::join(
            || {
                let mut c = own(&split.parts[0], x);
                self.forward::<LDLT>(&split.parts[0], &mut c);
                c
            },
            || {
                let mut c = own(&split.parts[1], x);
                self.forward::<LDLT>(&split.parts[1], &mut c);
                c
            },
        );
        for (i, x) in x.iter_mut().enumerate() {
            let base = if split.rest_col[i] { *x } else { 0.0 };
            *x = base + c0[i] + c1[i];
        }
        self.forward::<LDLT>(&split.rest, x);
        if LDLT {
            x.iter_mut().zip(&self.diag).for_each(|(x, d)| *x /= d);
        }
        self.backward::<LDLT>(&split.rest, x);
        let back = |part: &[u32]| {
            let mut c = x.to_vec();
            self.backward::<LDLT>(part, &mut c);
            c
        };
        let (c0, c1) = rayon::join(|| back(&split.parts[0]), || back(&split.parts[1]));
        for (part, c) in split.parts.iter().zip([&c0, &c1]) {
            for &s in part {
                let cols = self.cols(s as usize);
                x[cols.clone()].copy_from_slice(&c[cols]);
            }
        }
    }

    /// The columns of supernode s.
    fn cols(&self, s: usize) -> std::ops::Range<usize> {
        self.begin[s] as usize..self.begin[s + 1] as usize
    }

    /// Supernode s: its first column, columns, rows below, packed strict
    /// lower triangle and values below.
    #[inline(always)]
    fn block<'a, V>(
        &'a self,
        vals: &'a [V],
        s: usize,
    ) -> (usize, usize, &'a [u32], &'a [V], &'a [V]) {
        let (c0, nc) = (
            self.begin[s] as usize,
            (self.begin[s + 1] - self.begin[s]) as usize,
        );
        let rows = &self.rows[self.row_ptr[s]..self.row_ptr[s + 1]];
        let v = &vals[self.val_ptr[s]..self.val_ptr[s + 1]];
        let (tri, below) = v.split_at(nc * (nc - 1) / 2);
        (c0, nc, rows, tri, below)
    }

    /// L y = b over the supernodes `order` (children before parents), in
    /// place: faer's algorithm for one column (its sums in another order).
    /// Each supernode is a column sweep over its contiguous values, the
    /// products with the rows below gathered into and scattered from a
    /// short buffer, in 8-lane sums the compiler vectorises. (faer's own
    /// solve goes through its general matrix-product kernels for every
    /// supernode, and a tube's factor has thousands of small ones.)
    fn forward<const LDLT: bool>(&self, order: &[u32], x: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            unsafe fn avx2<const LDLT: bool>(p: &Packed, order: &[u32], x: &mut [f32]) {
                p.forward_any::<LDLT>(order, x)
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the processor has AVX2 (checked just above)
                return unsafe { avx2::<LDLT>(self, order, x) };
            }
        }
        self.forward_any::<LDLT>(order, x)
    }

    #[inline(always)]
    fn forward_any<const LDLT: bool>(&self, order: &[u32], x: &mut [f32]) {
        match &self.vals {
            Vals::F32(v) => self.forward_body::<LDLT, f32>(v, order, x),
            Vals::Bf16(v) => self.forward_body::<LDLT, Bf16>(v, order, x),
        }
    }

    /// Lᵀ x = y over the supernodes `order` (children before parents, as
    /// for [`Packed::forward`]), walked from the last.
    fn backward<const LDLT: bool>(&self, order: &[u32], x: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            unsafe fn avx2<const LDLT: bool>(p: &Packed, order: &[u32], x: &mut [f32]) {
                p.backward_any::<LDLT>(order, x)
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the processor has AVX2 (checked just above)
                return unsafe { avx2::<LDLT>(self, order, x) };
            }
        }
        self.backward_any::<LDLT>(order, x)
    }

    #[inline(always)]
    fn backward_any<const LDLT: bool>(&self, order: &[u32], x: &mut [f32]) {
        match &self.vals {
            Vals::F32(v) => self.backward_body::<LDLT, f32>(v, order, x),
            Vals::Bf16(v) => self.backward_body::<LDLT, Bf16>(v, order, x),
        }
    }

    #[inline(always)]
    fn forward_body<const LDLT: bool, V: Val>(&self, vals: &[V], order: &[u32], x: &mut [f32]) {
        let mut tmp: Vec<f32> = Vec::new();
        for &s in order {
            let (c0, nc, rows, tri, below) = self.block(vals, s as usize);
            let np = rows.len();
            let top = &mut x[c0..c0 + nc];
            for j in 0..nc {
                let xj = if LDLT {
                    top[j]
                } else {
                    top[j] / self.diag[c0 + j]
                };
                top[j] = xj;
                let (a, e) = tcol(nc, j);
                top[j + 1..]
                    .iter_mut()
                    .zip(&tri[a..e])
                    .for_each(|(t, &v)| *t -= v.f() * xj);
            }
            if np == 0 {
                continue;
            }
            tmp.clear();
            tmp.resize(np, 0.0);
            // two columns per sweep of tmp
            let mut j = 0;
            while j + 1 < nc {
                let (x0, x1) = (x[c0 + j], x[c0 + j + 1]);
                let b0 = &below[j * np..(j + 1) * np];
                let b1 = &below[(j + 1) * np..(j + 2) * np];
                tmp.iter_mut()
                    .zip(b0.iter().zip(b1))
                    .for_each(|(t, (&v0, &v1))| *t += v0.f() * x0 + v1.f() * x1);
                j += 2;
            }
            if j < nc {
                let xj = x[c0 + j];
                tmp.iter_mut()
                    .zip(&below[j * np..(j + 1) * np])
                    .for_each(|(t, &v)| *t += v.f() * xj);
            }
            for (&r, &t) in rows.iter().zip(&tmp) {
                x[r as usize] -= t;
            }
        }
    }

    #[inline(always)]
    fn backward_body<const LDLT: bool, V: Val>(&self, vals: &[V], order: &[u32], x: &mut [f32]) {
        let mut tmp: Vec<f32> = Vec::new();
        for &s in order.iter().rev() {
            let (c0, nc, rows, tri, below) = self.block(vals, s as usize);
            let np = rows.len();
            if np > 0 {
                tmp.clear();
                tmp.extend(rows.iter().map(|&r| x[r as usize]));
                for j in 0..nc {
                    x[c0 + j] -= dot8(&below[j * np..(j + 1) * np], &tmp);
                }
            }
            let top = &mut x[c0..c0 + nc];
            for j in (0..nc).rev() {
                let (a, e) = tcol(nc, j);
                let (head, tail) = top.split_at_mut(j + 1);
                let v = head[j] - dot8(&tri[a..e], tail);
                head[j] = if LDLT { v } else { v / self.diag[c0 + j] };
            }
        }
    }
}

/// Column j of a packed strict lower triangle of order nc: its range.
#[inline(always)]
fn tcol(nc: usize, j: usize) -> (usize, usize) {
    let o = j * (nc - 1) - j * j.saturating_sub(1) / 2;
    (o, o + nc - 1 - j)
}

/// Σ a_i b_i in eight running sums (so that the compiler may vectorise it).
#[inline(always)]
fn dot8<V: Val>(a: &[V], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k].f() * y[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x.f() * y;
    }
    s
}
