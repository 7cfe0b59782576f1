//! ep: the two-layer Aliev electrophysiology of SPEC §4.1 (eqs. 2.3–2.4,
//! Table 1), SMC layer (s) and ICC layer (i) on the same nodes:
//!
//! ```text
//! ∂u_s/∂t = k_s u_s(u_s−a_s)(1−u_s)·ρ + D_s ∇²u_s − v_s + F_s
//! ∂v_s/∂t = ε_s [λ_s(u_s−β_s) − v_s]
//! ∂u_i/∂t = k_i u_i(u_i−a_i)(1−u_i)·ρ + D_i ∇²u_i − v_i + F_i
//! ∂v_i/∂t = ε_i(z) [λ_i(u_i−β_i) − v_i]
//! F_s = α_s D_si (u_s − u_i),   F_i = α_i D_is (u_s − u_i)
//! ```
//!
//! ρ is the region's reaction multiplier, and D_s, D_i are scaled per
//! cell by `d_scale`. Time stepping is eq. 2.6: implicit Euler for the
//! diffusion, explicit reaction and coupling. The matrices M + Δt·D·K are
//! constant, so each is factored once and each step only solves.
//!
//! Two discretisations of the same equations: a 1-D cable by finite
//! differences (the reference), and P1 on the wall's tetrahedra.

use gut_fem::{Csc, Factor, FemError, P1};
use rayon::prelude::*;
use serde::Serialize;

/// Table 1; the `[ep]` section of a bundle's `parameters.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Aliev {
    pub k_s: f64,
    pub a_s: f64,
    pub beta_s: f64,
    pub lambda_s: f64,
    pub epsilon_s: f64,
    pub alpha_s: f64,
    pub d_si: f64,
    pub d_s: f64,
    pub k_i: f64,
    pub a_i: f64,
    pub beta_i: f64,
    pub lambda_i: f64,
    pub alpha_i: f64,
    pub d_is: f64,
    pub d_i: f64,
}

impl Aliev {
    pub fn table1() -> Aliev {
        Aliev {
            k_s: 10.0,
            a_s: 0.06,
            beta_s: 0.0,
            lambda_s: 8.0,
            epsilon_s: 0.15,
            alpha_s: 1.0,
            d_si: 0.3,
            d_s: 0.4,
            k_i: 7.0,
            a_i: 0.5,
            beta_i: 0.5,
            lambda_i: 8.0,
            alpha_i: -1.0,
            d_is: 0.3,
            d_i: 0.04,
        }
    }
}

/// The four fields at every node.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct State {
    pub u_s: Vec<f64>,
    pub v_s: Vec<f64>,
    pub u_i: Vec<f64>,
    pub v_i: Vec<f64>,
}

impl State {
    pub fn rest(n: usize) -> State {
        State {
            u_s: vec![0.0; n],
            v_s: vec![0.0; n],
            u_i: vec![0.0; n],
            v_i: vec![0.0; n],
        }
    }
}

/// A saved state: the step it was taken after and the time step, so that
/// a run restarted from it continues with the same bits as one that was
/// never stopped.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub step: u64,
    pub dt: f64,
    pub state: State,
}

impl Checkpoint {
    /// File layout (little-endian), version 2: the 8 bytes `GUTEPCK2`, the
    /// node count and the step (u64 each), the time step (f64), then u_s,
    /// v_s, u_i and v_i (f64 each, node order), and last the SHA-256 of
    /// every byte before it (32 bytes). Version 1 (`GUTEPCK1`) is the same
    /// without the checksum; it is still read, and said to be unverified.
    pub const MAGIC: &'static [u8; 8] = b"GUTEPCK2";
    /// The first version's header (no checksum).
    pub const MAGIC_V1: &'static [u8; 8] = b"GUTEPCK1";
    /// The checksum's length in bytes.
    pub const CHECKSUM: usize = 32;

    /// The time it was taken at.
    pub fn t(&self) -> f64 {
        self.step as f64 * self.dt
    }

    pub fn write(&self, w: &mut dyn std::io::Write) -> std::io::Result<()> {
        use sha2::Digest;
        let n = self.state.u_s.len();
        let mut b = Vec::with_capacity(32 + 32 * n + Self::CHECKSUM);
        b.extend_from_slice(Self::MAGIC);
        b.extend_from_slice(&(n as u64).to_le_bytes());
        b.extend_from_slice(&self.step.to_le_bytes());
        b.extend_from_slice(&self.dt.to_le_bytes());
        for f in [
            &self.state.u_s,
            &self.state.v_s,
            &self.state.u_i,
            &self.state.v_i,
        ] {
            for x in f {
                b.extend_from_slice(&x.to_le_bytes());
            }
        }
        let sum = sha2::Sha256::digest(&b);
        b.extend_from_slice(&sum);
        w.write_all(&b)
    }

    /// Read one back: the checkpoint and whether its checksum was verified
    /// (`false` for version 1, which has none). `Err` says what is wrong
    /// when it is not a sound checkpoint: not one at all, truncated, a
    /// checksum that does not match (a damaged file), or a value that is
    /// not a number.
    pub fn read(bytes: &[u8]) -> Result<(Checkpoint, bool), String> {
        use sha2::Digest;
        let word = |k: usize| -> Result<[u8; 8], String> {
            bytes
                .get(8 * k..8 * k + 8)
                .and_then(|s| s.try_into().ok())
                .ok_or_else(|| "it is truncated".to_string())
        };
        let head = word(0)?;
        let verified = if head == *Self::MAGIC {
            true
        } else if head == *Self::MAGIC_V1 {
            false
        } else {
            return Err("it is not an EP checkpoint (no GUTEPCK2 or GUTEPCK1 header)".into());
        };
        let n = u64::from_le_bytes(word(1)?);
        let step = u64::from_le_bytes(word(2)?);
        let dt = f64::from_le_bytes(word(3)?);
        let trailer = if verified { Self::CHECKSUM as u64 } else { 0 };
        let want = n
            .checked_mul(32)
            .and_then(|b| b.checked_add(32 + trailer))
            .filter(|&b| b == bytes.len() as u64);
        let Some(_) = want else {
            return Err(format!(
                "it has {} bytes, which is not the size of a checkpoint of {n} nodes ({}): it is truncated or damaged",
                bytes.len(),
                n.saturating_mul(32).saturating_add(32 + trailer)
            ));
        };
        let n = n as usize;
        if verified {
            let (body, sum) = bytes.split_at(bytes.len() - Self::CHECKSUM);
            if sha2::Sha256::digest(body).as_slice() != sum {
                return Err(
                    "its checksum does not match its contents: the file is damaged (a changed byte); \
                     restart from another checkpoint, or from rest"
                        .into(),
                );
            }
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(format!("its time step is {dt}, not a positive number"));
        }
        let names = ["u_s", "v_s", "u_i", "v_i"];
        let mut fields = Vec::with_capacity(4);
        for (k, name) in names.iter().enumerate() {
            let f: Vec<f64> = bytes[32 + 8 * k * n..32 + 8 * (k + 1) * n]
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                .collect();
            if let Some(i) = f.iter().position(|x| !x.is_finite()) {
                return Err(format!(
                    "it holds {} in {name} at node {i}: not a state to start from",
                    f[i]
                ));
            }
            fields.push(f);
        }
        let v_i = fields.pop().unwrap_or_default();
        let u_i = fields.pop().unwrap_or_default();
        let v_s = fields.pop().unwrap_or_default();
        let u_s = fields.pop().unwrap_or_default();
        Ok((
            Checkpoint {
                step,
                dt,
                state: State { u_s, v_s, u_i, v_i },
            },
            verified,
        ))
    }
}

/// One explicit reaction and coupling update of node values: returns the
/// right-hand sides u + Δt·(reaction − v + F) for the two u's and the new
/// v's (each v from the old u and v).
#[inline]
fn react(m: &Aliev, dt: f64, eps_i: f64, rho: f64, us: f64, vs: f64, ui: f64, vi: f64) -> [f64; 4] {
    let fs = m.alpha_s * m.d_si * (us - ui);
    let fi = m.alpha_i * m.d_is * (us - ui);
    let rs = rho * m.k_s * us * (us - m.a_s) * (1.0 - us);
    let ri = rho * m.k_i * ui * (ui - m.a_i) * (1.0 - ui);
    [
        us + dt * (rs - vs + fs),
        vs + dt * m.epsilon_s * (m.lambda_s * (us - m.beta_s) - vs),
        ui + dt * (ri - vi + fi),
        vi + dt * eps_i * (m.lambda_i * (ui - m.beta_i) - vi),
    ]
}

/// The reaction step on every node in parallel: u's become the
/// right-hand sides of the diffusion solves (before the mass matrix), v's
/// their new values.
pub fn react_all(m: &Aliev, dt: f64, eps_i: &[f64], rho: &[f64], s: &mut State) {
    let State { u_s, v_s, u_i, v_i } = s;
    u_s.par_iter_mut()
        .zip(v_s.par_iter_mut())
        .zip(u_i.par_iter_mut().zip(v_i.par_iter_mut()))
        .zip(eps_i.par_iter().zip(rho.par_iter()))
        .with_min_len(1024)
        .for_each(|(((us, vs), (ui, vi)), (&e, &r))| {
            let [a, b, c, d] = react(m, dt, e, r, *us, *vs, *ui, *vi);
            *us = a;
            *vs = b;
            *ui = c;
            *vi = d;
        });
}

/// The point model (no diffusion) at excitability `eps_i`: its period,
/// from upward crossings of `threshold` by u_i after `settle` time units.
pub fn point_period(m: &Aliev, eps_i: f64, dt: f64, settle: f64, threshold: f64) -> Option<f64> {
    let mut s = [0.0f64; 4];
    let mut t = 0.0;
    let mut crossings = Vec::new();
    let steps = ((settle + 400.0) / dt) as usize;
    for _ in 0..steps {
        let prev = s[2];
        s = react(m, dt, eps_i, 1.0, s[0], s[1], s[2], s[3]);
        t += dt;
        if t > settle {
            crossings.extend(upward_crossing(t, dt, prev, s[2], threshold));
        }
    }
    if crossings.len() < 3 {
        return None;
    }
    let k = crossings.len() - 1;
    Some((crossings[k] - crossings[1]) / (k - 1) as f64)
}

/// When a signal that was `prev` at t − dt and is `now` at t crosses
/// `threshold` upwards, by linear interpolation (None when it does not):
/// the one crossing rule of the time loop, the point model and sampled
/// traces.
pub fn upward_crossing(t: f64, dt: f64, prev: f64, now: f64, threshold: f64) -> Option<f64> {
    (prev < threshold && now >= threshold).then(|| t - dt * (now - threshold) / (now - prev))
}

/// Upward threshold crossings of a sampled signal, interpolated.
pub fn crossings(t: &[f64], u: &[f64], threshold: f64) -> Vec<f64> {
    (1..u.len().min(t.len()))
        .filter_map(|k| upward_crossing(t[k], t[k] - t[k - 1], u[k - 1], u[k], threshold))
        .collect()
}

/// Frequency (cycles/min) at time `at` over the window [at − window, at]:
/// complete cycles between the first and last crossing inside it.
pub fn frequency_at(cross: &[f64], at: f64, window: f64) -> Option<f64> {
    let inside: Vec<f64> = cross
        .iter()
        .copied()
        .filter(|&c| c <= at && c >= at - window)
        .collect();
    if inside.len() < 2 {
        return None;
    }
    let span = inside[inside.len() - 1] - inside[0];
    (span > 0.0).then(|| 60.0 * (inside.len() - 1) as f64 / span)
}

/// Entrainment: the first sample time after which the relative spread of
/// the probes' frequencies, (max − min)/mean, stays below `tol` to the end.
/// `freq[p][k]` is probe p's frequency at `times[k]` (None: not yet known).
pub fn entrained_at(times: &[f64], freq: &[Vec<Option<f64>>], tol: f64) -> Option<f64> {
    let spread = |k: usize| -> Option<f64> {
        let v: Option<Vec<f64>> = freq.iter().map(|f| f[k]).collect();
        let v = v?;
        let (lo, hi) = v
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        Some((hi - lo) / mean)
    };
    let mut since = None;
    for k in 0..times.len() {
        match spread(k) {
            Some(s) if s < tol => {
                if since.is_none() {
                    since = Some(times[k]);
                }
            }
            _ => since = None,
        }
    }
    since
}

/// 1-D cable of `n` nodes spaced `dx` (no-flux ends), finite differences,
/// implicit diffusion by the Thomas algorithm.
pub struct Cable {
    pub n: usize,
    pub dx: f64,
    pub eps_i: Vec<f64>,
    pub state: State,
    diag_s: Vec<f64>,
    diag_i: Vec<f64>,
    off_s: f64,
    off_i: f64,
    dt: f64,
    model: Aliev,
}

impl Cable {
    pub fn new(model: Aliev, length: f64, n: usize, dt: f64, eps_i: impl Fn(f64) -> f64) -> Cable {
        let dx = length / (n - 1) as f64;
        let rs = model.d_s * dt / (dx * dx);
        let ri = model.d_i * dt / (dx * dx);
        // (I − Δt D Δ) with mirrored ghost nodes at the ends
        let diag = |r: f64| (0..n).map(|_| 1.0 + 2.0 * r).collect::<Vec<f64>>();
        Cable {
            n,
            dx,
            eps_i: (0..n).map(|k| eps_i(k as f64 * dx)).collect(),
            state: State::rest(n),
            diag_s: diag(rs),
            diag_i: diag(ri),
            off_s: -rs,
            off_i: -ri,
            dt,
            model,
        }
    }

    fn thomas(diag: &[f64], off: f64, b: &mut [f64]) {
        let n = b.len();
        // super-diagonal c_k = off (2·off at the first row: mirrored end),
        // sub-diagonal a_k = off (2·off at the last row)
        let mut c = vec![0.0; n];
        let sup = |k: usize| if k == 0 { 2.0 * off } else { off };
        let sub = |k: usize| if k == n - 1 { 2.0 * off } else { off };
        c[0] = sup(0) / diag[0];
        b[0] /= diag[0];
        for k in 1..n {
            let m = diag[k] - sub(k) * c[k - 1];
            if k < n - 1 {
                c[k] = sup(k) / m;
            }
            b[k] = (b[k] - sub(k) * b[k - 1]) / m;
        }
        for k in (0..n - 1).rev() {
            b[k] -= c[k] * b[k + 1];
        }
    }

    pub fn step(&mut self) {
        let ones = vec![1.0; self.n];
        react_all(&self.model, self.dt, &self.eps_i, &ones, &mut self.state);
        Self::thomas(&self.diag_s, self.off_s, &mut self.state.u_s);
        Self::thomas(&self.diag_i, self.off_i, &mut self.state.u_i);
    }
}

/// Which mass matrix multiplies the time derivative.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mass {
    Lumped,
    Consistent,
}

/// How each step solves (M + Δt D K) u^{n+1} = M u*, u* the state after
/// the reaction update.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Directly, with the double-precision Cholesky factor.
    Double,
    /// As the correction from u*: u^{n+1} = u* + A⁻¹(−Δt D K u*), the
    /// residual of u* exact (a product with K in double precision) and A⁻¹
    /// applied with a single-precision factor. The correction is the
    /// step's diffusion, a small part of u, and single precision's
    /// relative error applies to it alone; reading half the bytes, the
    /// solve takes about half the time (the step's cost is almost all
    /// solves, bound by reading the factor).
    Single,
}

/// P1 on tetrahedra: (M + Δt D K) u^{n+1} = M r^n for each layer.
pub struct Tissue {
    pub state: State,
    pub eps_i: Vec<f64>,
    /// Reaction multiplier per node.
    pub rho: Vec<f64>,
    mass: Mass,
    lumped: Vec<f64>,
    consistent: Option<Csc>,
    fac_s: Factor,
    fac_i: Factor,
    /// The stiffness K (with `d_scale`), for the residual of a correction.
    stiffness: Csc,
    precision: Precision,
    dt: f64,
    model: Aliev,
    /// Seconds spent in the solves and in the reaction updates.
    pub solve_seconds: f64,
    pub reaction_seconds: f64,
}

impl Tissue {
    /// `d_scale` per cell; `reaction_scale` per cell (averaged to nodes by
    /// volume); `eps_i` per node.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        p1: &P1,
        model: Aliev,
        dt: f64,
        mass: Mass,
        precision: Precision,
        eps_i: Vec<f64>,
        d_scale: &[f64],
        reaction_scale: &[f64],
    ) -> Result<Tissue, FemError> {
        let k = p1.stiffness(Some(d_scale));
        let lumped = p1.lumped_mass();
        let factor = |a: &Csc| match precision {
            Precision::Double => Factor::new(a),
            Precision::Single => Factor::new_single(a),
        };
        let (fac_s, fac_i, consistent) = match mass {
            Mass::Consistent => {
                let m = p1.mass();
                (
                    factor(&m.add_scaled(dt * model.d_s, &k))?,
                    factor(&m.add_scaled(dt * model.d_i, &k))?,
                    Some(m),
                )
            }
            Mass::Lumped => (
                factor(&k.scaled_plus_diagonal(dt * model.d_s, &lumped))?,
                factor(&k.scaled_plus_diagonal(dt * model.d_i, &lumped))?,
                None,
            ),
        };
        let n = p1.n_nodes;
        let mut rho = vec![0.0; n];
        let mut w = vec![0.0; n];
        for (c, t) in p1.tets.iter().enumerate() {
            for &v in t {
                rho[v as usize] += p1.volumes[c] * reaction_scale[c];
                w[v as usize] += p1.volumes[c];
            }
        }
        for (r, w) in rho.iter_mut().zip(&w) {
            *r = if *w > 0.0 { *r / w } else { 1.0 };
        }
        Ok(Tissue {
            state: State::rest(n),
            eps_i,
            rho,
            mass,
            lumped,
            consistent,
            fac_s,
            fac_i,
            stiffness: k,
            precision,
            dt,
            model,
            solve_seconds: 0.0,
            reaction_seconds: 0.0,
        })
    }

    fn apply_mass(&self, u: &mut Vec<f64>) {
        match (&self.mass, &self.consistent) {
            (Mass::Consistent, Some(m)) => {
                let mut y = vec![0.0; u.len()];
                m.mul_vec(u, &mut y);
                *u = y;
            }
            _ => u
                .par_iter_mut()
                .zip(self.lumped.par_iter())
                .for_each(|(x, m)| *x *= m),
        }
    }

    pub fn step(&mut self) {
        let t0 = std::time::Instant::now();
        react_all(
            &self.model,
            self.dt,
            &self.eps_i,
            &self.rho,
            &mut self.state,
        );
        let t1 = std::time::Instant::now();
        match self.precision {
            Precision::Double => {
                let mut us = std::mem::take(&mut self.state.u_s);
                let mut ui = std::mem::take(&mut self.state.u_i);
                self.apply_mass(&mut us);
                self.apply_mass(&mut ui);
                let (fs, fi) = (&self.fac_s, &self.fac_i);
                rayon::join(|| fs.solve_in_place(&mut us), || fi.solve_in_place(&mut ui));
                self.state.u_s = us;
                self.state.u_i = ui;
            }
            Precision::Single => {
                // u = u* + A⁻¹ r, r = M u* − A u* = −Δt D K u* (either mass);
                // both layers' K u* in one pass over K
                let n = self.state.u_s.len();
                let (mut rs, mut ri) = (vec![0.0; n], vec![0.0; n]);
                self.stiffness
                    .mul_vec2(&self.state.u_s, &self.state.u_i, &mut rs, &mut ri);
                let correct = |f: &Factor, c: f64, r: &mut Vec<f64>, u: &mut Vec<f64>| {
                    r.iter_mut().for_each(|v| *v *= -c);
                    f.solve_in_place(r);
                    u.iter_mut().zip(r.iter()).for_each(|(u, d)| *u += d);
                };
                let (cs, ci) = (self.dt * self.model.d_s, self.dt * self.model.d_i);
                let (fs, fi) = (&self.fac_s, &self.fac_i);
                let (us, ui) = (&mut self.state.u_s, &mut self.state.u_i);
                rayon::join(
                    || correct(fs, cs, &mut rs, us),
                    || correct(fi, ci, &mut ri, ui),
                );
            }
        }
        let t2 = std::time::Instant::now();
        self.reaction_seconds += (t1 - t0).as_secs_f64();
        self.solve_seconds += (t2 - t1).as_secs_f64();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn a_checkpoint() -> Checkpoint {
        let n = 7;
        let f = |k: f64| (0..n).map(|i| k + 0.125 * i as f64).collect::<Vec<f64>>();
        Checkpoint {
            step: 1234,
            dt: 0.1,
            state: State {
                u_s: f(0.0),
                v_s: f(1.0),
                u_i: f(2.0),
                v_i: f(3.0),
            },
        }
    }

    #[test]
    fn a_checkpoint_reads_back_verified_and_every_flipped_bit_is_refused() {
        let cp = a_checkpoint();
        let mut b = Vec::new();
        cp.write(&mut b).unwrap();
        assert_eq!(&b[..8], Checkpoint::MAGIC);
        assert_eq!(b.len(), 32 + 32 * 7 + Checkpoint::CHECKSUM);
        let (back, verified) = Checkpoint::read(&b).unwrap();
        assert_eq!(back, cp);
        assert!(verified);
        // one flipped bit anywhere, header, payload or checksum: refused
        for byte in 0..b.len() {
            for bit in [0u8, 3, 7] {
                let mut d = b.clone();
                d[byte] ^= 1 << bit;
                assert!(
                    Checkpoint::read(&d).is_err(),
                    "bit {bit} of byte {byte} flipped and read back"
                );
            }
        }
        let mut d = b.clone();
        d[40] ^= 1;
        let why = Checkpoint::read(&d).unwrap_err();
        assert!(why.contains("checksum does not match"), "{why}");
        // truncated, or a node count that lies
        assert!(Checkpoint::read(&b[..b.len() - 1])
            .unwrap_err()
            .contains("truncated"));
        let mut d = b.clone();
        d[8..16].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(Checkpoint::read(&d).is_err());
    }

    #[test]
    fn a_first_version_checkpoint_is_read_unverified_and_a_nan_is_named() {
        let cp = a_checkpoint();
        let mut b = Vec::new();
        cp.write(&mut b).unwrap();
        // version 1: the same bytes, its own header and no checksum
        let mut v1 = b[..b.len() - Checkpoint::CHECKSUM].to_vec();
        v1[..8].copy_from_slice(Checkpoint::MAGIC_V1);
        let (back, verified) = Checkpoint::read(&v1).unwrap();
        assert_eq!(back, cp);
        assert!(!verified);
        // a NaN in the state, with a sound checksum: named, with its node
        let mut bad = cp.clone();
        bad.state.u_i[4] = f64::NAN;
        let mut b = Vec::new();
        bad.write(&mut b).unwrap();
        let why = Checkpoint::read(&b).unwrap_err();
        assert!(why.contains("NaN in u_i at node 4"), "{why}");
        assert!(Checkpoint::read(b"GUTEPCK3xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx")
            .unwrap_err()
            .contains("not an EP checkpoint"));
    }

    fn eps(z: f64) -> f64 {
        0.032 + 0.05 * (-z / 68.0).exp()
    }

    #[test]
    fn the_point_model_oscillates_faster_where_excitability_is_higher() {
        let m = Aliev::table1();
        let p0 = point_period(&m, eps(0.0), 0.01, 200.0, 0.5).unwrap();
        let p50 = point_period(&m, eps(50.0), 0.01, 200.0, 0.5).unwrap();
        assert!(p0 < p50, "{p0} vs {p50}");
        // a few cycles per minute, as the slow waves of the colon
        let f0 = 60.0 / p0;
        assert!(f0 > 3.0 && f0 < 12.0, "{f0} cpm");
    }

    /// The 1-D reference (SPEC §4.1): a 50 cm cable of Table 1 entrains
    /// every point of the probes' span (1–36 cm) to one frequency, that of
    /// the proximal end within 2 %.
    #[test]
    fn a_50_cm_cable_entrains_to_the_proximal_frequency() {
        let m = Aliev::table1();
        let dt = 0.1;
        let mut c = Cable::new(m, 50.0, 501, dt, eps);
        let probes: Vec<usize> = (1..=36).map(|k| k * 10).collect();
        let mut cross: Vec<Vec<f64>> = vec![vec![]; probes.len()];
        let mut prev = vec![0.0; probes.len()];
        let steps = 7000;
        for k in 1..=steps {
            c.step();
            let t = k as f64 * dt;
            for (j, &p) in probes.iter().enumerate() {
                let u = c.state.u_s[p];
                if prev[j] < 0.5 && u >= 0.5 {
                    cross[j].push(t - dt * (u - 0.5) / (u - prev[j]));
                }
                prev[j] = u;
            }
        }
        let times: Vec<f64> = (60..=700).map(|x| x as f64).collect();
        let freq: Vec<Vec<Option<f64>>> = cross
            .iter()
            .map(|c| times.iter().map(|&t| frequency_at(c, t, 60.0)).collect())
            .collect();
        let at = entrained_at(&times, &freq, 0.01).expect("entrains within 700 s");
        // (measured: 404 s; the reference experiment saw about 550 s)
        assert!(at > 200.0 && at < 600.0, "entrained at {at} s");
        let f_end: Vec<f64> = freq.iter().map(|f| f.last().unwrap().unwrap()).collect();
        let f = f_end.iter().sum::<f64>() / f_end.len() as f64;
        let proximal = 60.0 / point_period(&m, eps(0.0), dt, 200.0, 0.5).unwrap();
        assert!(
            (f - proximal).abs() < 0.02 * proximal,
            "{f} vs {proximal} cpm"
        );
        // distal points oscillate slower on their own: entrainment is real
        let distal = 60.0 / point_period(&m, eps(36.0), dt, 200.0, 0.5).unwrap();
        assert!(distal < 0.95 * f, "{distal} vs {f}");
    }

    #[test]
    fn frequency_analysis_of_a_known_signal() {
        let t: Vec<f64> = (0..6000).map(|k| k as f64 * 0.1).collect();
        // 6 cycles/min for 300 s, then 5
        let u: Vec<f64> = t
            .iter()
            .map(|&x| {
                if x < 300.0 {
                    (2.0 * std::f64::consts::PI * x / 10.0).sin()
                } else {
                    (2.0 * std::f64::consts::PI * (x - 300.0) / 12.0).sin()
                }
            })
            .collect();
        let c = crossings(&t, &u, 0.5);
        let f = frequency_at(&c, 250.0, 60.0).unwrap();
        assert!((f - 6.0).abs() < 1e-6, "{f}");
        let f = frequency_at(&c, 550.0, 60.0).unwrap();
        assert!((f - 5.0).abs() < 1e-6, "{f}");
        // two probes agreeing from t = 40 on
        let times: Vec<f64> = (0..100).map(|k| k as f64).collect();
        let a: Vec<Option<f64>> = times.iter().map(|_| Some(6.0)).collect();
        let b: Vec<Option<f64>> = times
            .iter()
            .map(|&x| Some(if x < 40.0 { 5.0 } else { 6.01 }))
            .collect();
        assert_eq!(entrained_at(&times, &[a, b], 0.01), Some(40.0));
    }

    /// The single-precision correction stays with the direct double solve:
    /// over 100 s of waves running down a tube (kicked at one end, the
    /// excitability graded along it), the largest difference in u_s at any
    /// node and step is below 1e-6 of the range of u_s, with either mass
    /// matrix.
    #[test]
    fn the_single_precision_correction_stays_within_1e_6_of_the_double_solve() {
        let m = gut_mesh::samples::annulus_tets(1.0, 1.4, 20.0, 2, 12, 60);
        let p1 = P1::new(&m.vertices, &m.tets).unwrap();
        let nt = m.tets.len();
        let eps: Vec<f64> = m.vertices.iter().map(|p| eps(p.z)).collect();
        let d_scale: Vec<f64> = (0..nt)
            .map(|c| 1.0 + 0.5 * (c as f64 * 0.1).sin())
            .collect();
        let run = |mass, precision| {
            let mut t = Tissue::new(
                &p1,
                Aliev::table1(),
                0.1,
                mass,
                precision,
                eps.clone(),
                &d_scale,
                &vec![1.0; nt],
            )
            .unwrap();
            for (v, p) in m.vertices.iter().enumerate() {
                if p.z < 1.0 {
                    t.state.u_i[v] = 0.9;
                }
            }
            let mut history = Vec::new();
            for _ in 0..1000 {
                t.step();
                history.push(t.state.u_s.clone());
            }
            history
        };
        // both masses: the lumped one's single factor has its subnormal
        // entries flushed to zero
        for mass in [Mass::Consistent, Mass::Lumped] {
            let (single, double) = (run(mass, Precision::Single), run(mass, Precision::Double));
            let (mut worst, mut lo, mut hi) = (0.0f64, f64::INFINITY, f64::NEG_INFINITY);
            for (a, b) in single.iter().zip(&double) {
                for (x, y) in a.iter().zip(b) {
                    worst = worst.max((x - y).abs());
                    lo = lo.min(*y);
                    hi = hi.max(*y);
                }
            }
            // waves ran: u_s went through its upstroke
            assert!(hi - lo > 0.8, "{mass:?}: u_s range {lo}…{hi}");
            assert!(
                worst < 1e-6 * (hi - lo),
                "{mass:?}: largest difference {worst:.3e}"
            );
            // and the two are not the same computation
            assert!(worst > 0.0);
        }
    }
}
