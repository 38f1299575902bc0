//! Control-basis composition (seed 001): gradient descent, the subject-to null-space operator,
//! cascades of priorities, and virtual fingers (seed 001 Eq. 4–5).

use nalgebra::{DMatrix, DVector, Vector3};

use crate::contact::Contact;
use crate::error::LearnError;

/// Gradients with squared norm below this are treated as zero (the superior has converged, so it
/// constrains nothing and the subordinate passes through unprojected).
pub const ZERO_GRADIENT: f64 = 1e-24;

/// Relative singular-value cut-off of the pseudo-inverse in [`null_space_projector`]:
/// singular values below `PINV_RTOL · σ_max` count as zero.
pub const PINV_RTOL: f64 = 1e-10;

/// Greedy gradient-descent step of one controller: `Δe = −K ∇φ`.
pub fn descent_step(gradient: &DVector<f64>, gain: f64) -> DVector<f64> {
    gradient * (-gain)
}

/// Subject-to composition `φ_sub ◁ φ_sup`: `Δe = Δe_sup + N Δe_sub` with
/// `N = I − g gᵀ/(gᵀg)`, `g = ∇φ_sup` (seed 001). The result's subordinate part lies in the null
/// space of the superior's linearisation, so to first order it does not disturb `φ_sup`.
///
/// If `gᵀg <` [`ZERO_GRADIENT`] then `N = I`. On a length mismatch this returns a vector of NaN
/// of the superior step's length (never panics); use [`try_subject_to`] for a typed error.
pub fn subject_to(
    superior_grad: &DVector<f64>,
    superior_step: &DVector<f64>,
    subordinate_step: &DVector<f64>,
) -> DVector<f64> {
    try_subject_to(superior_grad, superior_step, subordinate_step)
        .unwrap_or_else(|_| DVector::from_element(superior_step.len(), f64::NAN))
}

/// [`subject_to`] with a typed error on mismatched lengths.
pub fn try_subject_to(
    superior_grad: &DVector<f64>,
    superior_step: &DVector<f64>,
    subordinate_step: &DVector<f64>,
) -> Result<DVector<f64>, LearnError> {
    let n = superior_grad.len();
    for (what, v) in [
        ("superior step", superior_step),
        ("subordinate step", subordinate_step),
    ] {
        if v.len() != n {
            return Err(LearnError::Dimension {
                what,
                expected: n,
                got: v.len(),
            });
        }
    }
    let gg = superior_grad.norm_squared();
    let projected = if gg < ZERO_GRADIENT {
        subordinate_step.clone()
    } else {
        // N v = v − g (gᵀv)/(gᵀg), without forming N.
        subordinate_step - superior_grad * (superior_grad.dot(subordinate_step) / gg)
    };
    Ok(superior_step + projected)
}

/// `N = I − G⁺G` for gradients stacked as the rows of `G`: the projector onto the common null
/// space of all of them (`n × n`, `n` = gradient length). With no gradients, `N = I`.
pub fn null_space_projector(grads: &[DVector<f64>], n: usize) -> Result<DMatrix<f64>, LearnError> {
    if grads.is_empty() {
        return Ok(DMatrix::identity(n, n));
    }
    for g in grads {
        if g.len() != n {
            return Err(LearnError::Dimension {
                what: "gradient",
                expected: n,
                got: g.len(),
            });
        }
        if g.iter().any(|x| !x.is_finite()) {
            return Err(LearnError::NonFinite("gradient"));
        }
    }
    let g = DMatrix::from_fn(grads.len(), n, |r, c| grads[r][c]);
    let svd = g.clone().svd(true, true);
    let smax = svd.singular_values.iter().cloned().fold(0.0, f64::max);
    if smax * smax < ZERO_GRADIENT {
        return Ok(DMatrix::identity(n, n));
    }
    let pinv = svd
        .pseudo_inverse(PINV_RTOL * smax)
        .map_err(|e| LearnError::Solver(e.to_string()))?;
    Ok(DMatrix::identity(n, n) - pinv * g)
}

/// Cascade `φ_m ◁ … ◁ φ_2 ◁ φ_1` (index 0 is the most superior):
/// `Δe = Δe_1 + N_1 Δe_2 + N_12 Δe_3 + …`, `N_1..k = I − G⁺G`, `G` = the gradients of levels
/// `1..k` as rows. For two levels this equals [`subject_to`]. `grads[k]` and `steps[k]` belong to
/// level `k`; the last level's gradient is not used.
pub fn subject_to_cascade(
    grads: &[DVector<f64>],
    steps: &[DVector<f64>],
) -> Result<DVector<f64>, LearnError> {
    let Some(first) = steps.first() else {
        return Err(LearnError::NotEnough("cascade needs at least one level"));
    };
    if grads.len() + 1 < steps.len() {
        return Err(LearnError::Dimension {
            what: "cascade gradients (one per superior level)",
            expected: steps.len() - 1,
            got: grads.len(),
        });
    }
    let n = first.len();
    let mut out = DVector::zeros(n);
    for (k, step) in steps.iter().enumerate() {
        if step.len() != n {
            return Err(LearnError::Dimension {
                what: "cascade step",
                expected: n,
                got: step.len(),
            });
        }
        let projector = null_space_projector(&grads[..k], n)?;
        out += projector * step;
    }
    Ok(out)
}

/// The three-level intersegmental grasp controller of seed 001 Eq. 2:
/// `φ_kinematic ◁ φ_moment ◁ φ_force`.
pub fn subject_to3(
    force: (&DVector<f64>, &DVector<f64>),
    moment: (&DVector<f64>, &DVector<f64>),
    kinematic_step: &DVector<f64>,
) -> Result<DVector<f64>, LearnError> {
    subject_to_cascade(
        &[force.0.clone(), moment.0.clone()],
        &[force.1.clone(), moment.1.clone(), kinematic_step.clone()],
    )
}

/// A virtual finger (seed 001 Eq. 4–5): contacts acting as one frictionless contact at
/// `x_VF = Σ x_i / |VF|` with normal `n_VF = Σ n_i / ‖Σ n_i‖`.
///
/// Degenerate input never panics: no contacts give a NaN position and normal; normals summing to
/// (near) zero give a NaN normal. Use [`try_virtual_finger`] for a typed error.
pub fn virtual_finger(contacts: &[Contact]) -> Contact {
    try_virtual_finger(contacts).unwrap_or_else(|_| {
        let nan = Vector3::from_element(f64::NAN);
        let position = if contacts.is_empty() {
            nan
        } else {
            mean_position(contacts)
        };
        Contact {
            position,
            normal: nan,
        }
    })
}

fn mean_position(contacts: &[Contact]) -> Vector3<f64> {
    contacts
        .iter()
        .fold(Vector3::zeros(), |a, c| a + c.position)
        / contacts.len() as f64
}

/// [`virtual_finger`] with typed errors.
pub fn try_virtual_finger(contacts: &[Contact]) -> Result<Contact, LearnError> {
    if contacts.is_empty() {
        return Err(LearnError::NotEnough("virtual finger of no contacts"));
    }
    if contacts.iter().any(|c| !c.is_finite()) {
        return Err(LearnError::NonFinite("virtual finger contact"));
    }
    let sum = contacts.iter().fold(Vector3::zeros(), |a, c| a + c.normal);
    let len = sum.norm();
    if len < 1e-12 {
        return Err(LearnError::DegenerateNormal(len));
    }
    Ok(Contact {
        position: mean_position(contacts),
        normal: sum / len,
    })
}
