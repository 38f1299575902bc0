//! Wrench residuals of frictionless unit contact forces (seed 000 Eq. 1–2, seed 001 Sec. 4.1) and
//! their gradients with respect to contact positions on the surface.
//!
//! Every contact applies a unit force along its inward normal `n_i`; `r_i = p_i − center`.
//!
//! * force residual `ρ_f = Σ n_i`, potential `φ_f = ρ_fᵀρ_f`;
//! * moment residual `ρ_m = Σ r_i × n_i`, potential `φ_m = ρ_mᵀρ_m`;
//! * wrench residual `ρ = [ρ_f; ρ_m]`, `ε = ρᵀρ = φ_f + φ_m` (force/torque weighting `M = I`, sums
//!   not means: seed 001 writes a mean over `k` contacts, which only rescales ε by `1/k²`; we keep
//!   seed 000's sum so that ε is comparable across contact subsets of equal size).
//!
//! ## Gradients
//! A controller moves contact `i` by a displacement `δp_i` in the tangent plane of the surface at
//! `p_i` and then re-contacts. How the normal changes under that displacement is given by a local
//! surface model of curvature `κ_i ≥ 0` (seed 001: a **sphere** of radius `1/κ_i` for the force
//! residual, an **infinite plane** — `κ_i = 0` — for the moment residual). On the sphere model,
//! to first order `δn_i = −κ_i P_i δp_i` with `P_i = I − n_i n_iᵀ`. Then
//!
//! ```text
//! ∂φ_f/∂p_i = −2 κ_i P_i ρ_f
//! ∂φ_m/∂p_i =  2 ( n_i × ρ_m + κ_i P_i (r_i × ρ_m) )
//! ∂ε/∂p_i   = ∂φ_f/∂p_i + ∂φ_m/∂p_i
//! ```
//!
//! Each gradient is a 3-vector **in the tangent plane** at `p_i`, in the contacts' frame. Its
//! normal component is exactly zero, and correctly so: displacing `p_i` along `n_i` changes
//! neither `n_i` nor `r_i × n_i` (`(δ n_i) × n_i = 0`), so ε does not depend on it. Gradient descent moves the contact by `−K ∇_i` and re-projects it onto
//! the surface. [`epsilon_gradient_tangent`] gives the same gradient as 2 tangent coordinates per
//! contact (basis [`crate::contact::tangent_basis`]), the natural space for [`crate::control`].
//!
//! All functions here are plain arithmetic: NaN in gives NaN out (no panics). A curvature slice
//! shorter than the contact list is padded with `0` (plane) — documented, not an error.

use nalgebra::{DVector, Vector3, Vector6};

use crate::contact::{Contact, tangent_basis};

/// Force residual `ρ_f = Σ n_i`.
pub fn force_residual(contacts: &[Contact]) -> Vector3<f64> {
    contacts
        .iter()
        .fold(Vector3::zeros(), |acc, c| acc + c.normal)
}

/// Moment residual `ρ_m = Σ (p_i − center) × n_i`.
pub fn moment_residual(contacts: &[Contact], center: &Vector3<f64>) -> Vector3<f64> {
    contacts.iter().fold(Vector3::zeros(), |acc, c| {
        acc + (c.position - center).cross(&c.normal)
    })
}

/// Wrench residual `ρ = Σ_i [n_i ; r_i × n_i]`, `r_i = p_i − center` (seed 000 Eq. 1).
pub fn wrench_residual(contacts: &[Contact], center: &Vector3<f64>) -> Vector6<f64> {
    let f = force_residual(contacts);
    let m = moment_residual(contacts, center);
    Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z)
}

/// Squared wrench residual `ε = ρᵀρ` (seed 000 Eq. 2).
pub fn epsilon(contacts: &[Contact], center: &Vector3<f64>) -> f64 {
    wrench_residual(contacts, center).norm_squared()
}

/// Force-residual potential `φ_f = ‖Σ n_i‖²`.
pub fn force_potential(contacts: &[Contact]) -> f64 {
    force_residual(contacts).norm_squared()
}

/// Moment-residual potential `φ_m = ‖Σ r_i × n_i‖²`.
pub fn moment_potential(contacts: &[Contact], center: &Vector3<f64>) -> f64 {
    moment_residual(contacts, center).norm_squared()
}

/// Curvatures `κ_i = 1/‖p_i − center‖` of the spheres about `center` through each contact: a
/// convenient default local model when the true surface curvature is unknown (0 if a contact
/// sits at the center).
pub fn sphere_curvatures(contacts: &[Contact], center: &Vector3<f64>) -> Vec<f64> {
    contacts
        .iter()
        .map(|c| {
            let d = (c.position - center).norm();
            if d > 0.0 { 1.0 / d } else { 0.0 }
        })
        .collect()
}

fn kappa(curvature: &[f64], i: usize) -> f64 {
    curvature.get(i).copied().unwrap_or(0.0)
}

fn project_tangent(n: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    v - n * n.dot(v)
}

/// `∂φ_f/∂p_i = −2 κ_i P_i ρ_f` for every contact (sphere model of curvature `curvature[i]`).
/// Zero on planes: a planar contact's normal does not change when it slides.
pub fn force_potential_gradient(contacts: &[Contact], curvature: &[f64]) -> Vec<Vector3<f64>> {
    let rf = force_residual(contacts);
    contacts
        .iter()
        .enumerate()
        .map(|(i, c)| project_tangent(&c.normal, &rf) * (-2.0 * kappa(curvature, i)))
        .collect()
}

/// `∂φ_m/∂p_i = 2 (n_i × ρ_m + κ_i P_i (r_i × ρ_m))` for every contact. Pass `&[]` for seed 001's
/// infinite-plane model (`κ = 0`, gradient `2 n_i × ρ_m`).
pub fn moment_potential_gradient(
    contacts: &[Contact],
    center: &Vector3<f64>,
    curvature: &[f64],
) -> Vec<Vector3<f64>> {
    let rm = moment_residual(contacts, center);
    contacts
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let r = c.position - center;
            let planar = c.normal.cross(&rm);
            let curved = project_tangent(&c.normal, &r.cross(&rm));
            (planar + curved * kappa(curvature, i)) * 2.0
        })
        .collect()
}

/// `∂ε/∂p_i` for every contact, on local spheres of curvature `curvature[i]` (`&[]`: planes).
pub fn epsilon_gradient(
    contacts: &[Contact],
    center: &Vector3<f64>,
    curvature: &[f64],
) -> Vec<Vector3<f64>> {
    force_potential_gradient(contacts, curvature)
        .into_iter()
        .zip(moment_potential_gradient(contacts, center, curvature))
        .map(|(f, m)| f + m)
        .collect()
}

/// Stack per-contact 3-vectors into one `3k` vector `[g_1; g_2; …]`.
pub fn stack(per_contact: &[Vector3<f64>]) -> DVector<f64> {
    DVector::from_iterator(
        per_contact.len() * 3,
        per_contact.iter().flat_map(|v| [v.x, v.y, v.z]),
    )
}

/// Express per-contact tangent vectors in tangent coordinates: a `2k` vector
/// `[g_1·t1_1, g_1·t2_1, g_2·t1_2, …]` with `(t1_i, t2_i) = tangent_basis(n_i)`.
pub fn to_tangent(contacts: &[Contact], per_contact: &[Vector3<f64>]) -> DVector<f64> {
    DVector::from_iterator(
        contacts.len() * 2,
        contacts.iter().enumerate().flat_map(|(i, c)| {
            let g = per_contact.get(i).copied().unwrap_or_else(Vector3::zeros);
            let (t1, t2) = tangent_basis(&c.normal);
            [g.dot(&t1), g.dot(&t2)]
        }),
    )
}

/// Inverse of [`to_tangent`]: tangent coordinates back to per-contact 3-vector displacements.
/// Missing coordinates (a short vector) count as 0.
pub fn from_tangent(contacts: &[Contact], coords: &DVector<f64>) -> Vec<Vector3<f64>> {
    contacts
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (t1, t2) = tangent_basis(&c.normal);
            let a = coords.get(2 * i).copied().unwrap_or(0.0);
            let b = coords.get(2 * i + 1).copied().unwrap_or(0.0);
            t1 * a + t2 * b
        })
        .collect()
}

/// `∂ε/∂(tangent coordinates)`: [`epsilon_gradient`] via [`to_tangent`], a `2k` vector.
pub fn epsilon_gradient_tangent(
    contacts: &[Contact],
    center: &Vector3<f64>,
    curvature: &[f64],
) -> DVector<f64> {
    to_tangent(contacts, &epsilon_gradient(contacts, center, curvature))
}

/// `∂φ_f/∂(tangent coordinates)`, a `2k` vector.
pub fn force_potential_gradient_tangent(contacts: &[Contact], curvature: &[f64]) -> DVector<f64> {
    to_tangent(contacts, &force_potential_gradient(contacts, curvature))
}

/// `∂φ_m/∂(tangent coordinates)`, a `2k` vector.
pub fn moment_potential_gradient_tangent(
    contacts: &[Contact],
    center: &Vector3<f64>,
    curvature: &[f64],
) -> DVector<f64> {
    to_tangent(
        contacts,
        &moment_potential_gradient(contacts, center, curvature),
    )
}
