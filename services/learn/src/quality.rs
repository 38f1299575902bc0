//! Grasp quality: the minimum friction coefficient μ₀ (seed 000) and the Ferrari–Canny L1
//! ε-metric.
//!
//! # μ₀ — definition used
//! μ₀ is the smallest Coulomb friction coefficient μ for which there are contact forces `f_i`
//! with
//! * every `f_i` inside its friction cone: `‖f_i − (f_i·n_i) n_i‖ ≤ μ (f_i·n_i)`, `f_i·n_i ≥ 0`
//!   (point contacts with friction, no torsional friction);
//! * **not all zero**, normalised as **Σ_i f_i·n_i = 1** (the cones are homogeneous, so any
//!   non-zero solution can be scaled to this; the normalisation keeps the problem a bounded SOCP
//!   and excludes the trivial `f = 0`);
//! * **zero net wrench**: `Σ f_i = 0` and `Σ r̃_i × f_i = 0`, `r̃_i = (p_i − center)/λ`,
//!   `λ = max_i ‖p_i − center‖` (1 if all contacts sit on the center). Because the net force is
//!   zero, the net moment does not depend on the reference point, so `center` and `λ` do not
//!   change μ₀; `λ` only keeps the moment rows of the solver's problem of order 1 so that one
//!   absolute tolerance fits every object size.
//!
//! This is seed 000's "minimum friction coefficient for G to have a null space of rank ≥ 1 in
//! the final configuration": the existence of a non-zero equilibrating (internal) force — not
//! full force closure (two point contacts can never resist a torque about the line joining them,
//! yet have μ₀ = 0 when antipodal; see [`ferrari_canny`] for full closure).
//!
//! # μ₀ — computation
//! * μ₀ = 0 if the frictionless problem (forces along the normals only) is feasible;
//! * `f64::INFINITY` if it is infeasible at the search bound [`MU_MAX`] = 10 (cone half-angle
//!   84.3°: a grasp needing more is worthless, and its reward `1 − μ₀` is off any useful scale);
//! * otherwise bisection on μ over `(0, MU_MAX]` until the bracket is narrower than
//!   [`MU_TOL`] = 1e-6 (24 steps); the upper end (a μ shown feasible) is returned.
//!
//! Each step solves, with clarabel, the SOCP `min t s.t. ‖W f‖₂ ≤ t`, cones, `Σ f·n = 1`, and
//! calls μ feasible when `t* ≤` [`RESIDUAL_TOL`]. Minimising the residual, instead of asking
//! for `W f = 0` exactly, keeps every subproblem feasible, so the solver never has to certify
//! infeasibility near the boundary.
//!
//! For exactly two contacts [`mu0`] uses the closed form [`mu0_two_contacts`] (tested to agree
//! with the SOCP): the two forces must be equal, opposite and along the line joining the contacts,
//! so μ₀ = tan of the larger angle between a normal and that line.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{Vector3, Vector6};

use crate::contact::{Contact, tangent_basis};
use crate::error::LearnError;

/// Upper bound of the μ₀ search; above it μ₀ is reported as `f64::INFINITY`.
pub const MU_MAX: f64 = 10.0;
/// Width of the final bisection bracket on μ.
pub const MU_TOL: f64 = 1e-6;
/// A μ is feasible when the minimal net-wrench norm (per unit total normal force, moments in
/// units of λ) is at most this.
pub const RESIDUAL_TOL: f64 = 1e-7;

/// The score the haptic experiment rewards: `1 − min(μ₀, 2)`, in `[−1, 1]`; clamping at 2 keeps
/// non-closures (μ₀ = ∞) and very poor grasps from dominating averages and Q-values. NaN → −1.
pub fn score(mu0: f64) -> f64 {
    if mu0.is_nan() {
        return -1.0;
    }
    1.0 - mu0.clamp(0.0, 2.0)
}

/// Validate and normalise: non-finite input is an error, normals are rescaled to unit length
/// (sensor normals converted from f32 are off by ~1e-7; the quality measures are defined for unit
/// normals), and a (near) zero normal is an error.
fn check_contacts(contacts: &[Contact], center: &Vector3<f64>) -> Result<Vec<Contact>, LearnError> {
    if contacts.iter().any(|c| !c.is_finite()) || center.iter().any(|x| !x.is_finite()) {
        return Err(LearnError::NonFinite("contacts/center"));
    }
    contacts
        .iter()
        .map(|c| Contact::new(c.position, c.normal))
        .collect()
}

/// μ₀ (see the module docs). Normals need not be exactly unit: they are normalised. Never
/// panics: non-finite input or a zero normal gives NaN, a
/// solver failure gives NaN; fewer than two contacts give `f64::INFINITY` (one contact can not
/// be in equilibrium). Use [`try_mu0`] for typed errors.
pub fn mu0(contacts: &[Contact], center: &Vector3<f64>) -> f64 {
    try_mu0(contacts, center).unwrap_or(f64::NAN)
}

/// [`mu0`] with typed errors.
pub fn try_mu0(contacts: &[Contact], center: &Vector3<f64>) -> Result<f64, LearnError> {
    let contacts = check_contacts(contacts, center)?;
    match contacts.len() {
        0 | 1 => Ok(f64::INFINITY),
        2 => Ok(mu0_two_contacts(&contacts[0], &contacts[1])),
        _ => mu0_bracketed(&contacts, center),
    }
}

fn tan_of_angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    // tan of the angle between unit vectors a and b; ∞ at or beyond 90°.
    let cos = a.dot(b);
    if cos <= 0.0 {
        return f64::INFINITY;
    }
    a.cross(b).norm() / cos
}

/// Closed-form μ₀ of two contacts: with `d` the unit vector from contact 1 to contact 2,
/// `μ₀ = min(tan max(∠(n₁, d), ∠(n₂, −d)), tan max(∠(n₁, −d), ∠(n₂, d)))` (the second term is the
/// rarely-met case of contacts pushing apart, e.g. inside a ring); ∞ when either angle reaches
/// 90° or the result exceeds [`MU_MAX`]. Coincident contacts: `tan(∠(n₁, −n₂)/2)`.
pub fn mu0_two_contacts(c1: &Contact, c2: &Contact) -> f64 {
    let delta = c2.position - c1.position;
    let len = delta.norm();
    let (n1, n2) = (c1.normal, c2.normal);
    let mu = if len < 1e-12 {
        // f₁ = −f₂ in both cones: the best direction bisects n₁ and −n₂.
        let cos = (n1.dot(&(-n2))).clamp(-1.0, 1.0);
        let half = 0.5 * cos.acos();
        if half >= std::f64::consts::FRAC_PI_2 - 1e-12 {
            f64::INFINITY
        } else {
            half.tan()
        }
    } else {
        let d = delta / len;
        let push = tan_of_angle(&n1, &d).max(tan_of_angle(&n2, &(-d)));
        let pull = tan_of_angle(&n1, &(-d)).max(tan_of_angle(&n2, &d));
        push.min(pull)
    };
    if mu > MU_MAX { f64::INFINITY } else { mu }
}

/// μ₀ by bisection with SOCP feasibility (see the module docs), for any number of contacts.
pub fn mu0_socp(contacts: &[Contact], center: &Vector3<f64>) -> Result<f64, LearnError> {
    let contacts = check_contacts(contacts, center)?;
    if contacts.len() < 2 {
        return Ok(f64::INFINITY);
    }
    let problem = Mu0Problem::new(&contacts, center);
    if !problem.feasible(MU_MAX)? {
        return Ok(f64::INFINITY);
    }
    bisect(&problem, MU_MAX)
}

/// μ₀ under the paper's unit-force reading (a diagnostic): every contact carries the same normal
/// force, 1/k of the total, instead of any split with some contacts idle. Seed 000's controller
/// presses every finger with a unit inward force, and then three unit normals on a box's faces
/// leave a net force that only friction can absorb (three contacts on two opposite faces and a
/// third: 0.5), where free forces let the opposite pair do it alone (0). Two contacts keep
/// [`mu0_two_contacts`]: their equilibrium forces are equal and opposite along the line between
/// them already, and equal *normal* loads would need equal angles to that line.
/// `f64::INFINITY` above [`MU_MAX`] or with fewer than two contacts.
pub fn mu0_loaded(contacts: &[Contact], center: &Vector3<f64>) -> Result<f64, LearnError> {
    let contacts = check_contacts(contacts, center)?;
    match contacts.len() {
        0 | 1 => return Ok(f64::INFINITY),
        2 => return Ok(mu0_two_contacts(&contacts[0], &contacts[1])),
        _ => {}
    }
    let mut problem = Mu0Problem::new(&contacts, center);
    problem.loaded = true;
    if !problem.feasible(MU_MAX)? {
        return Ok(f64::INFINITY);
    }
    bisect(&problem, MU_MAX)
}

/// Smallest feasible μ in `[0, hi]`, `hi` known feasible: 0 if frictionless works, else
/// bisection to [`MU_TOL`].
fn bisect(problem: &Mu0Problem, hi: f64) -> Result<f64, LearnError> {
    if problem.feasible(0.0)? {
        return Ok(0.0);
    }
    let (mut lo, mut hi) = (0.0, hi);
    while hi - lo > MU_TOL {
        let mid = 0.5 * (lo + hi);
        if problem.feasible(mid)? {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok(hi)
}

/// μ₀ of three or more contacts, bracketed by the best pair: a pair's equilibrium (the others
/// carrying no force) is an equilibrium of the whole set, so `μ₀ ≤ min over pairs` of the
/// closed form. A zero bound needs no solver at all; a finite one replaces the check at
/// [`MU_MAX`] and shortens the bisection.
fn mu0_bracketed(contacts: &[Contact], center: &Vector3<f64>) -> Result<f64, LearnError> {
    let mut bound = f64::INFINITY;
    for i in 0..contacts.len() {
        for j in i + 1..contacts.len() {
            bound = bound.min(mu0_two_contacts(&contacts[i], &contacts[j]));
        }
    }
    if bound == 0.0 {
        return Ok(0.0);
    }
    let problem = Mu0Problem::new(contacts, center);
    if bound.is_infinite() {
        if !problem.feasible(MU_MAX)? {
            return Ok(f64::INFINITY);
        }
        bound = MU_MAX;
    }
    bisect(&problem, bound)
}

/// The minimal net-wrench norm `min ‖W f‖` over forces in cones of friction `mu` with
/// `Σ f·n = 1` — the quantity μ₀'s bisection thresholds. Exposed for diagnostics and tests.
pub fn min_residual(
    contacts: &[Contact],
    center: &Vector3<f64>,
    mu: f64,
) -> Result<f64, LearnError> {
    let contacts = check_contacts(contacts, center)?;
    check_mu(mu)?;
    if contacts.is_empty() {
        return Err(LearnError::NotEnough("no contacts"));
    }
    Mu0Problem::new(&contacts, center).residual(mu)
}

struct Mu0Problem {
    /// Per contact: normal, t1, t2 and their wrench columns `[d; r̃ × d]`.
    columns: Vec<[Vector6<f64>; 3]>,
    /// Every normal force fixed at 1/k ([`mu0_loaded`]) instead of Σ aᵢ = 1, aᵢ ≥ 0.
    loaded: bool,
}

fn wrench_of(d: &Vector3<f64>, r: &Vector3<f64>) -> Vector6<f64> {
    let m = r.cross(d);
    Vector6::new(d.x, d.y, d.z, m.x, m.y, m.z)
}

fn length_scale(contacts: &[Contact], center: &Vector3<f64>) -> f64 {
    let l = contacts
        .iter()
        .map(|c| (c.position - center).norm())
        .fold(0.0, f64::max);
    if l > 0.0 { l } else { 1.0 }
}

impl Mu0Problem {
    fn new(contacts: &[Contact], center: &Vector3<f64>) -> Self {
        let lambda = length_scale(contacts, center);
        let columns = contacts
            .iter()
            .map(|c| {
                let r = (c.position - center) / lambda;
                let (t1, t2) = tangent_basis(&c.normal);
                [
                    wrench_of(&c.normal, &r),
                    wrench_of(&t1, &r),
                    wrench_of(&t2, &r),
                ]
            })
            .collect();
        Self {
            columns,
            loaded: false,
        }
    }

    fn feasible(&self, mu: f64) -> Result<bool, LearnError> {
        Ok(self.residual(mu)? <= RESIDUAL_TOL)
    }

    /// `min t s.t. ‖W x‖ ≤ t, Σ a_i = 1, a_i ≥ 0, ‖(b_i, c_i)‖ ≤ μ a_i`, where contact i's force
    /// is `a_i n_i + b_i t1_i + c_i t2_i`. At μ = 0 the tangential variables are dropped (a
    /// zero-radius cone has no interior, which interior-point methods dislike).
    fn residual(&self, mu: f64) -> Result<f64, LearnError> {
        let k = self.columns.len();
        let per = if mu > 0.0 { 3 } else { 1 };
        let nx = per * k + 1;
        let t_col = nx - 1;
        let (mut ri, mut ci, mut vi) = (Vec::new(), Vec::new(), Vec::new());
        let mut b = Vec::new();
        let mut cones = Vec::new();
        let mut row = 0usize;
        if self.loaded {
            // a_i = 1/k (zero cone: b − A x = 0).
            for i in 0..k {
                ri.push(row);
                ci.push(per * i);
                vi.push(1.0);
                b.push(1.0 / k as f64);
                row += 1;
            }
            cones.push(SupportedConeT::ZeroConeT(k));
        } else {
            // Σ a_i = 1 (zero cone: b − A x = 0).
            for i in 0..k {
                ri.push(row);
                ci.push(per * i);
                vi.push(1.0);
            }
            b.push(1.0);
            row += 1;
            cones.push(SupportedConeT::ZeroConeT(1));
            // a_i ≥ 0.
            for i in 0..k {
                ri.push(row);
                ci.push(per * i);
                vi.push(-1.0);
                b.push(0.0);
                row += 1;
            }
            cones.push(SupportedConeT::NonnegativeConeT(k));
        }
        // Friction cones (μ a_i, b_i, c_i) ∈ SOC(3).
        if per == 3 {
            for i in 0..k {
                for (j, coef) in [(0, mu), (1, 1.0), (2, 1.0)] {
                    ri.push(row + j);
                    ci.push(3 * i + j);
                    vi.push(-coef);
                    b.push(0.0);
                }
                row += 3;
                cones.push(SupportedConeT::SecondOrderConeT(3));
            }
        }
        // (t, W x) ∈ SOC(7).
        ri.push(row);
        ci.push(t_col);
        vi.push(-1.0);
        b.push(0.0);
        for r in 0..6 {
            for (i, cols) in self.columns.iter().enumerate() {
                for (j, col) in cols.iter().take(per).enumerate() {
                    if col[r] != 0.0 {
                        ri.push(row + 1 + r);
                        ci.push(per * i + j);
                        vi.push(-col[r]);
                    }
                }
            }
            b.push(0.0);
        }
        row += 7;
        cones.push(SupportedConeT::SecondOrderConeT(7));

        let a = CscMatrix::new_from_triplets(row, nx, ri, ci, vi);
        let p = CscMatrix::zeros((nx, nx));
        let mut q = vec![0.0; nx];
        q[t_col] = 1.0;
        let settings = DefaultSettings {
            verbose: false,
            ..DefaultSettings::default()
        };
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| LearnError::Solver(e.to_string()))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                Ok(solver.solution.x[t_col].max(0.0))
            }
            s => Err(LearnError::Solver(format!("{s:?} at mu = {mu}"))),
        }
    }
}

/// The Ferrari–Canny L1 ε-metric: the radius of the largest origin-centred ball inside the convex
/// hull of the primitive wrenches `w_ij = [f_ij; r̃_i × f_ij]`, `f_ij = n_i + μ (cos θ_j t1_i +
/// sin θ_j t2_i)`, `θ_j = 2πj/m`, `m = cone_edges` (each primitive has unit normal component, so
/// the hull is the wrench set of forces with `Σ normal forces ≤ 1`, μ₀'s normalisation);
/// `r̃_i = (p_i − center)/λ`, `λ = max ‖p_i − center‖` (torques per unit object radius, making the
/// metric dimensionless and scale-invariant). 0 when the origin is not strictly inside the hull —
/// i.e. not force closure. Two point contacts are therefore always 0 (no torque about their
/// line), as are contacts all on one face.
///
/// Exact facet search: every facet of the 6-D hull contains 5 linearly independent primitives; for
/// each such 5-subset the supporting hyperplanes `a·w = 1` through it form a line
/// `a = a₀ + t z`, and the admissible `t` interval's ends are the facets (`dist = 1/‖a‖`).
/// Cost O(C(N,5)·N), `N = contacts × cone_edges` (about 2 ms for 3 × 6, 10 ms for 3 × 8).
///
/// Never panics: invalid input gives NaN; see [`try_ferrari_canny`].
pub fn ferrari_canny(
    contacts: &[Contact],
    center: &Vector3<f64>,
    mu: f64,
    cone_edges: usize,
) -> f64 {
    try_ferrari_canny(contacts, center, mu, cone_edges).unwrap_or(f64::NAN)
}

/// Largest `contacts × cone_edges` accepted by [`try_ferrari_canny`] (C(48,5) ≈ 1.7 M ridges).
pub const FC_MAX_PRIMITIVES: usize = 48;

/// [`ferrari_canny`] with typed errors.
pub fn try_ferrari_canny(
    contacts: &[Contact],
    center: &Vector3<f64>,
    mu: f64,
    cone_edges: usize,
) -> Result<f64, LearnError> {
    let contacts = check_contacts(contacts, center)?;
    check_mu(mu)?;
    let edges = if mu == 0.0 { 1 } else { cone_edges };
    if mu > 0.0 && cone_edges < 3 {
        return Err(LearnError::InvalidParameter {
            name: "cone_edges",
            reason: "need at least 3 edges to linearise a cone",
        });
    }
    if contacts.len() * edges > FC_MAX_PRIMITIVES {
        return Err(LearnError::InvalidParameter {
            name: "cone_edges",
            reason: "contacts × cone_edges exceeds FC_MAX_PRIMITIVES",
        });
    }
    let lambda = length_scale(&contacts, center);
    let mut w: Vec<Vector6<f64>> = Vec::with_capacity(contacts.len() * edges);
    for c in &contacts {
        let r = (c.position - center) / lambda;
        let (t1, t2) = tangent_basis(&c.normal);
        for j in 0..edges {
            let th = std::f64::consts::TAU * j as f64 / edges as f64;
            let f = if mu == 0.0 {
                c.normal
            } else {
                c.normal + (t1 * th.cos() + t2 * th.sin()) * mu
            };
            w.push(wrench_of(&f, &r));
        }
    }
    Ok(hull_inradius(&w))
}

/// Radius of the largest origin-centred ball in conv(points) ⊂ R⁶, 0 if the origin is not
/// strictly inside. See [`ferrari_canny`] for the method.
pub fn hull_inradius(points: &[Vector6<f64>]) -> f64 {
    let n = points.len();
    if n < 7 {
        return 0.0;
    }
    // Full linear rank is necessary for an interior; also guards the ridge search below.
    let m = nalgebra::DMatrix::from_fn(6, n, |r, c| points[c][r]);
    let sv = m.singular_values();
    let smax = sv.iter().cloned().fold(0.0, f64::max);
    if smax == 0.0 || sv.iter().filter(|&&s| s > 1e-9 * smax).count() < 6 {
        return 0.0;
    }
    let scale = points.iter().map(|p| p.norm()).fold(0.0, f64::max);
    let mut search = Ridges {
        w: points,
        tol: 1e-9,
        beta_tol: 1e-10 * scale,
        best: f64::INFINITY,
        outside: false,
        basis: Vec::with_capacity(5),
        coef: Vec::with_capacity(5),
        alpha: vec![0.0; 6 * n],
    };
    search.descend(0);
    if search.outside || !search.best.is_finite() {
        0.0
    } else {
        search.best
    }
}

struct Ridges<'a> {
    w: &'a [Vector6<f64>],
    tol: f64,
    beta_tol: f64,
    best: f64,
    outside: bool,
    /// Orthonormal basis e_0..e_{k-1} of the chosen points' span (Gram–Schmidt).
    basis: Vec<Vector6<f64>>,
    /// a₀ = Σ coef_m e_m solves a₀·w_s = 1 for the chosen points s.
    coef: Vec<f64>,
    /// `alpha[k·N + j]` = a₀(first k chosen)·w_j, levels 0..=5 in one buffer (no allocation
    /// in the search).
    alpha: Vec<f64>,
}

impl Ridges<'_> {
    fn descend(&mut self, start: usize) {
        let k = self.basis.len();
        let n = self.w.len();
        for i in start..n {
            if self.outside || n - i < 5 - k {
                return;
            }
            let wi = self.w[i];
            let mut v = wi;
            for e in &self.basis {
                v -= e * e.dot(&wi);
            }
            let rkk = v.norm();
            if rkk <= 1e-9 * wi.norm().max(1e-300) {
                continue; // linearly dependent on the chosen ones
            }
            let e = v / rkk;
            let c = (1.0 - self.alpha[k * n + i]) / rkk;
            let (cur, next) = self.alpha.split_at_mut((k + 1) * n);
            let cur = &cur[k * n..];
            for (j, wj) in self.w.iter().enumerate() {
                next[j] = cur[j] + c * e.dot(wj);
            }
            self.basis.push(e);
            self.coef.push(c);
            if k + 1 == 5 {
                self.ridge();
            } else {
                self.descend(i + 1);
            }
            self.basis.pop();
            self.coef.pop();
        }
    }

    /// Chosen 5 points span a 5-space with unit normal z; supporting planes through them are
    /// `a = a₀ + t z` with `a·w_j ≤ 1` for all j.
    fn ridge(&mut self) {
        let z = complement(&self.basis);
        let n = self.w.len();
        let alpha = &self.alpha[5 * n..6 * n];
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY); // a·w ≤ 1 side
        let (mut lo2, mut hi2) = (f64::NEG_INFINITY, f64::INFINITY); // a·w ≥ 1 side (origin out)
        let (mut ok, mut ok2) = (true, true);
        let (mut any_pos, mut any_neg) = (false, false);
        for (wj, &a) in self.w.iter().zip(alpha) {
            let beta = z.dot(wj);
            if beta.abs() <= self.beta_tol {
                ok &= a <= 1.0 + self.tol;
                ok2 &= a >= 1.0 - self.tol;
                continue;
            }
            if beta > 0.0 {
                any_pos = true;
            } else {
                any_neg = true;
            }
            let t = (1.0 - a) / beta;
            if beta > 0.0 {
                hi = hi.min(t);
                lo2 = lo2.max(t);
            } else {
                lo = lo.max(t);
                hi2 = hi2.min(t);
            }
            // Most 5-subsets are no ridge: stop as soon as neither side can still be a facet
            // (and the origin-plane test has seen both signs).
            if any_pos
                && any_neg
                && (!ok || lo > hi + self.tol * (1.0 + hi.abs()))
                && (!ok2 || lo2 > hi2 + self.tol * (1.0 + lo2.abs()))
            {
                return;
            }
        }
        if !(any_pos && any_neg) {
            // The plane z·w = 0 through the origin supports the hull: origin on its boundary.
            self.outside = true;
            return;
        }
        let slack = |t: f64| self.tol * (1.0 + t.abs());
        if ok2 && lo2 <= hi2 + slack(lo2) {
            // A plane a·w = 1 with every point on the far side separates the origin.
            self.outside = true;
            return;
        }
        if ok && lo <= hi + slack(hi) {
            let a0 = self.coef.iter().map(|c| c * c).sum::<f64>();
            for t in [lo, hi] {
                if t.is_finite() {
                    let d = 1.0 / (a0 + t * t).sqrt();
                    self.best = self.best.min(d);
                }
            }
        }
    }
}

/// A unit vector orthogonal to the 5 orthonormal vectors in `basis`.
fn complement(basis: &[Vector6<f64>]) -> Vector6<f64> {
    let mut best = Vector6::zeros();
    let mut best_norm = -1.0;
    for axis in 0..6 {
        let mut v = Vector6::zeros();
        v[axis] = 1.0;
        for e in basis {
            v -= e * e[axis];
        }
        let nv = v.norm();
        if nv > best_norm {
            best_norm = nv;
            best = v;
        }
    }
    // One more pass of Gram–Schmidt for orthogonality to round-off.
    for e in basis {
        best -= e * e.dot(&best);
    }
    best / best.norm()
}

/// A friction coefficient must be a finite, non-negative number.
fn check_mu(mu: f64) -> Result<(), LearnError> {
    if !mu.is_finite() || mu < 0.0 {
        return Err(LearnError::InvalidParameter {
            name: "mu",
            reason: "must be finite and >= 0",
        });
    }
    Ok(())
}
