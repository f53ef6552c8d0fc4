//! Bilinear 4-node quadrilateral (Q4) in plane stress: element math without state (docs/physics.md §4).
//!
//! Node order is counter-clockwise with natural coordinates (−1,−1), (1,−1), (1,1), (−1,1) (§4.1).
//! Element vectors use the DOF order (u1, v1, u2, v2, u3, v3, u4, v4).

// Small dense element math reads best with explicit indices; `!(x > 0.0)` is used on purpose
// so that NaN fails the check.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use crate::{Error, Result};

/// Node coordinates of one element, counter-clockwise.
pub type Quad = [[f64; 2]; 4];

/// 1/√3 to the last bit (the 2×2 Gauss abscissa).
const G: f64 = 0.577_350_269_189_625_8;

/// The 2×2 Gauss points (±1/√3, ±1/√3), weight 1 each, in the node order (docs/physics.md §4.2).
pub const GAUSS_POINTS: [[f64; 2]; 4] = [[-G, -G], [G, -G], [G, G], [-G, G]];

/// Natural coordinates of the four nodes (§4.1).
pub const NODE_XI: [[f64; 2]; 4] = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];

/// The 2-D idealisation of a slab (`material.plane`, docs/physics.md §4.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Plane {
    /// A thin slab: σ_zz = 0 (the paper's).
    #[default]
    Stress,
    /// A long body (walls, dams, long members): ε_zz = 0; `thickness` is the slice modelled.
    Strain,
}

/// Linear-elastic isotropic material of a slab of constant thickness, in plane stress or
/// plane strain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Elastic2d {
    /// Young's modulus E (Pa).
    pub youngs_modulus: f64,
    /// Poisson's ratio ν (bond-based PD implies 1/3, the FE alone accepts (−1, ½)).
    pub poissons_ratio: f64,
    /// Thickness t (m).
    pub thickness: f64,
    /// Plane stress or plane strain.
    pub plane: Plane,
}

impl Elastic2d {
    /// Checks that E > 0, −1 < ν < ½ and t > 0, all finite.
    pub fn validate(&self) -> Result<()> {
        let (e, nu, t) = (self.youngs_modulus, self.poissons_ratio, self.thickness);
        if !(e.is_finite() && e > 0.0) {
            return Err(Error::InvalidInput(format!(
                "material.youngs_modulus must be finite and > 0, got {e}"
            )));
        }
        if !(nu.is_finite() && nu > -1.0 && nu < 0.5) {
            return Err(Error::InvalidInput(format!(
                "material.poissons_ratio must be in (-1, 0.5), got {nu}"
            )));
        }
        if !(t.is_finite() && t > 0.0) {
            return Err(Error::InvalidInput(format!(
                "material.thickness must be finite and > 0, got {t}"
            )));
        }
        Ok(())
    }

    /// Elasticity matrix D acting on engineering strains (εxx, εyy, γxy) (§4.2): in plane
    /// stress E/(1−ν²)·`[[1,ν,0],[ν,1,0],[0,0,(1−ν)/2]]`; in plane strain
    /// E/((1+ν)(1−2ν))·`[[1−ν,ν,0],[ν,1−ν,0],[0,0,(1−2ν)/2]]`, which is the plane-stress matrix
    /// of E/(1−ν²) and ν/(1−ν) ([`Elastic2d::plane_stress_equivalent`]).
    pub fn d_matrix(&self) -> [[f64; 3]; 3] {
        let (e, nu) = match self.plane {
            Plane::Stress => (self.youngs_modulus, self.poissons_ratio),
            Plane::Strain => {
                let eq = self.plane_stress_equivalent();
                (eq.youngs_modulus, eq.poissons_ratio)
            }
        };
        let c = e / (1.0 - nu * nu);
        [
            [c, c * nu, 0.0],
            [c * nu, c, 0.0],
            [0.0, 0.0, c * 0.5 * (1.0 - nu)],
        ]
    }

    /// The plane-stress material with the same D: itself in plane stress; E* = E/(1−ν²) and
    /// ν* = ν/(1−ν) in plane strain (the classical equivalence, §4.2).
    pub fn plane_stress_equivalent(&self) -> Elastic2d {
        match self.plane {
            Plane::Stress => *self,
            Plane::Strain => {
                let nu = self.poissons_ratio;
                Elastic2d {
                    youngs_modulus: self.youngs_modulus / (1.0 - nu * nu),
                    poissons_ratio: nu / (1.0 - nu),
                    plane: Plane::Stress,
                    ..*self
                }
            }
        }
    }
}

/// Shape functions N_a(ξ, η) = ¼(1 + ξ ξ_a)(1 + η η_a) (§4.1).
#[inline]
pub fn shape(xi: [f64; 2]) -> [f64; 4] {
    let mut n = [0.0; 4];
    for (a, na) in n.iter_mut().enumerate() {
        *na = 0.25 * (1.0 + xi[0] * NODE_XI[a][0]) * (1.0 + xi[1] * NODE_XI[a][1]);
    }
    n
}

/// Natural derivatives (∂N_a/∂ξ, ∂N_a/∂η) per node (§4.1).
#[inline]
pub fn shape_derivatives(xi: [f64; 2]) -> [[f64; 2]; 4] {
    let mut dn = [[0.0; 2]; 4];
    for (a, d) in dn.iter_mut().enumerate() {
        let [xa, ya] = NODE_XI[a];
        d[0] = 0.25 * xa * (1.0 + xi[1] * ya);
        d[1] = 0.25 * ya * (1.0 + xi[0] * xa);
    }
    dn
}

/// Isoparametric map x(ξ) = Σ N_a(ξ) x_a.
#[inline]
pub fn map(q: &Quad, xi: [f64; 2]) -> [f64; 2] {
    let n = shape(xi);
    let mut x = [0.0; 2];
    for a in 0..4 {
        x[0] += n[a] * q[a][0];
        x[1] += n[a] * q[a][1];
    }
    x
}

/// Jacobian J = [[Σ x_a ∂N_a/∂ξ, Σ y_a ∂N_a/∂ξ], [Σ x_a ∂N_a/∂η, Σ y_a ∂N_a/∂η]] (§4.2).
#[inline]
fn jacobian(q: &Quad, dn: &[[f64; 2]; 4]) -> [[f64; 2]; 2] {
    let mut j = [[0.0; 2]; 2];
    for a in 0..4 {
        j[0][0] += q[a][0] * dn[a][0];
        j[0][1] += q[a][1] * dn[a][0];
        j[1][0] += q[a][0] * dn[a][1];
        j[1][1] += q[a][1] * dn[a][1];
    }
    j
}

/// Global derivatives (∂N_a/∂x, ∂N_a/∂y) = J⁻¹(∂N_a/∂ξ, ∂N_a/∂η) and det J at ξ (§4.2).
///
/// Errors with [`Error::Mesh`] if det J is not positive and finite (inverted, degenerate or
/// clockwise element).
pub fn gradients(q: &Quad, xi: [f64; 2]) -> Result<([[f64; 2]; 4], f64)> {
    let dn = shape_derivatives(xi);
    let j = jacobian(q, &dn);
    let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
    if !(det.is_finite() && det > 0.0) {
        return Err(Error::Mesh(format!(
            "non-positive Jacobian determinant {det:e} at natural point ({}, {}) of element {q:?}",
            xi[0], xi[1]
        )));
    }
    let inv = 1.0 / det;
    let mut g = [[0.0; 2]; 4];
    for a in 0..4 {
        g[a][0] = inv * (j[1][1] * dn[a][0] - j[0][1] * dn[a][1]);
        g[a][1] = inv * (-j[1][0] * dn[a][0] + j[0][0] * dn[a][1]);
    }
    Ok((g, det))
}

/// Natural coordinates of point p by Newton's method from ξ = 0 (§4.4).
///
/// Stops when |Δξ| < 1e-12. The bilinear map of a convex quad converges in a handful of steps;
/// up to 50 steps are allowed for strongly distorted elements. Returns `None` if the iteration
/// breaks down (singular map, divergence, non-finite input) or does not converge. Points outside
/// the element are also mapped (|ξ| > 1) when Newton converges; [`locate`] filters those.
pub fn inverse_map(q: &Quad, p: [f64; 2]) -> Option<[f64; 2]> {
    if !(p[0].is_finite() && p[1].is_finite()) {
        return None;
    }
    let mut xi = [0.0f64; 2];
    for _ in 0..50 {
        let x = map(q, xi);
        let r = [x[0] - p[0], x[1] - p[1]];
        // J_map = ∂x/∂ξ = Jᵀ of §4.2.
        let j = jacobian(q, &shape_derivatives(xi));
        let (a, b, c, d) = (j[0][0], j[1][0], j[0][1], j[1][1]); // [[∂x/∂ξ, ∂x/∂η],[∂y/∂ξ, ∂y/∂η]]
        let det = a * d - b * c;
        if !(det.is_finite()) || det == 0.0 {
            return None;
        }
        let dxi = [(d * r[0] - b * r[1]) / det, (-c * r[0] + a * r[1]) / det];
        xi[0] -= dxi[0];
        xi[1] -= dxi[1];
        if !(xi[0].is_finite() && xi[1].is_finite()) || xi[0].abs() > 1e8 || xi[1].abs() > 1e8 {
            return None;
        }
        if dxi[0].hypot(dxi[1]) < 1e-12 {
            return Some(xi);
        }
    }
    // Round-off can keep |Δξ| just above 1e-12 for huge coordinates: accept a tiny residual.
    let x = map(q, xi);
    let size = (q[2][0] - q[0][0]).hypot(q[2][1] - q[0][1]);
    let res = (x[0] - p[0]).hypot(x[1] - p[1]);
    (res <= 1e-12 * size).then_some(xi)
}

/// Axis-aligned bounding box [xmin, ymin, xmax, ymax] of a quad.
pub fn bbox(q: &Quad) -> [f64; 4] {
    let mut b = [q[0][0], q[0][1], q[0][0], q[0][1]];
    for p in &q[1..] {
        b[0] = b[0].min(p[0]);
        b[1] = b[1].min(p[1]);
        b[2] = b[2].max(p[0]);
        b[3] = b[3].max(p[1]);
    }
    b
}

/// Natural coordinates of p if it lies in the element: |ξ|, |η| ≤ 1 + tol (§4.4, tol = 1e-9
/// there). A bounding box enlarged by tol × the element size filters far points first.
pub fn locate(q: &Quad, p: [f64; 2], tol: f64) -> Option<[f64; 2]> {
    let b = bbox(q);
    let m = tol.max(0.0) * (b[2] - b[0]).max(b[3] - b[1]) + 1e-14 * (b[2] - b[0] + b[3] - b[1]);
    if !(p[0] >= b[0] - m && p[0] <= b[2] + m && p[1] >= b[1] - m && p[1] <= b[3] + m) {
        return None;
    }
    let xi = inverse_map(q, p)?;
    let lim = 1.0 + tol.max(0.0);
    (xi[0].abs() <= lim && xi[1].abs() <= lim).then_some(xi)
}

/// Signed area by the shoelace formula (exact for straight-sided quads; > 0 if counter-clockwise).
pub fn area(q: &Quad) -> f64 {
    let mut s = 0.0;
    for a in 0..4 {
        let b = (a + 1) % 4;
        s += q[a][0] * q[b][1] - q[b][0] * q[a][1];
    }
    0.5 * s
}

/// Strain-displacement matrix B (3×8) from the global derivatives (§4.2).
#[inline]
fn b_matrix(g: &[[f64; 2]; 4]) -> [[f64; 8]; 3] {
    let mut b = [[0.0; 8]; 3];
    for a in 0..4 {
        b[0][2 * a] = g[a][0];
        b[1][2 * a + 1] = g[a][1];
        b[2][2 * a] = g[a][1];
        b[2][2 * a + 1] = g[a][0];
    }
    b
}

/// Element stiffness K_e = Σ_gp Bᵀ D B det J t (w = 1), 2×2 Gauss (§4.2).
pub fn stiffness(q: &Quad, mat: &Elastic2d) -> Result<[[f64; 8]; 8]> {
    mat.validate()?;
    let d = mat.d_matrix();
    let mut k = [[0.0; 8]; 8];
    for gp in GAUSS_POINTS {
        let (g, det) = gradients(q, gp)?;
        let b = b_matrix(&g);
        let w = det * mat.thickness;
        // DB (3×8)
        let mut db = [[0.0; 8]; 3];
        for i in 0..3 {
            for c in 0..8 {
                db[i][c] = d[i][0] * b[0][c] + d[i][1] * b[1][c] + d[i][2] * b[2][c];
            }
        }
        for r in 0..8 {
            for c in 0..8 {
                k[r][c] += w * (b[0][r] * db[0][c] + b[1][r] * db[1][c] + b[2][r] * db[2][c]);
            }
        }
    }
    // Symmetrise exactly (round-off of the two triangles).
    for r in 0..8 {
        for c in r + 1..8 {
            let s = 0.5 * (k[r][c] + k[c][r]);
            k[r][c] = s;
            k[c][r] = s;
        }
    }
    Ok(k)
}

/// Row-sum lumped mass m_a = ρ t ∫ N_a dA per node, the same in x and y (§4.3).
///
/// 2×2 Gauss is exact here (N_a det J is at most quadratic in each natural coordinate).
pub fn lumped_mass(q: &Quad, density: f64, thickness: f64) -> Result<[f64; 4]> {
    if !(density.is_finite() && density > 0.0) {
        return Err(Error::InvalidInput(format!(
            "material.density must be finite and > 0, got {density}"
        )));
    }
    if !(thickness.is_finite() && thickness > 0.0) {
        return Err(Error::InvalidInput(format!(
            "material.thickness must be finite and > 0, got {thickness}"
        )));
    }
    let mut m = [0.0; 4];
    for gp in GAUSS_POINTS {
        let (_, det) = gradients(q, gp)?;
        let n = shape(gp);
        for a in 0..4 {
            m[a] += density * thickness * n[a] * det;
        }
    }
    Ok(m)
}

/// Engineering strains ε = B d_e = (εxx, εyy, γxy) at the four Gauss points (§4.2).
pub fn gauss_strains(q: &Quad, de: &[f64; 8]) -> Result<[[f64; 3]; 4]> {
    let mut out = [[0.0; 3]; 4];
    for (k, gp) in GAUSS_POINTS.into_iter().enumerate() {
        let (g, _) = gradients(q, gp)?;
        let mut e = [0.0; 3];
        for a in 0..4 {
            let (u, v) = (de[2 * a], de[2 * a + 1]);
            e[0] += g[a][0] * u;
            e[1] += g[a][1] * v;
            e[2] += g[a][1] * u + g[a][0] * v;
        }
        out[k] = e;
    }
    Ok(out)
}

/// Stress σ = D ε = (σxx, σyy, τxy) (§4.2).
#[inline]
pub fn stress(mat: &Elastic2d, strain: [f64; 3]) -> [f64; 3] {
    let d = mat.d_matrix();
    let mut s = [0.0; 3];
    for i in 0..3 {
        s[i] = d[i][0] * strain[0] + d[i][1] * strain[1] + d[i][2] * strain[2];
    }
    s
}

/// Maximum principal strain ε1 = (εxx+εyy)/2 + √(((εxx−εyy)/2)² + (γxy/2)²) (§4.2; crack
/// detection §5.4).
#[inline]
pub fn max_principal_strain(e: [f64; 3]) -> f64 {
    let c = 0.5 * (e[0] + e[1]);
    let r = (0.5 * (e[0] - e[1])).hypot(0.5 * e[2]);
    c + r
}

/// Maximum principal stress σ1 = (σxx+σyy)/2 + √(((σxx−σyy)/2)² + τxy²) of the stress D ε
/// (§4.2): the Rankine measure of crack detection for softening materials (docs/physics.md §5.4
/// step 5), which compares it with the tensile strength.
#[inline]
pub fn max_principal_stress(mat: &Elastic2d, strain: [f64; 3]) -> f64 {
    let s = stress(mat, strain);
    0.5 * (s[0] + s[1]) + (0.5 * (s[0] - s[1])).hypot(s[2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, SymmetricEigen};

    fn concrete() -> Elastic2d {
        Elastic2d {
            youngs_modulus: 22e9,
            poissons_ratio: 1.0 / 3.0,
            thickness: 0.2,
            plane: Plane::Stress,
        }
    }

    /// Deterministic pseudo-random numbers in [0, 1) (splitmix64).
    fn rng(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    fn distorted() -> Vec<Quad> {
        vec![
            [[0.0, 0.0], [2.0, 0.3], [2.4, 1.9], [-0.3, 1.2]],
            [[0.1, -0.2], [1.0, 0.0], [0.7, 0.6], [0.0, 1.1]],
            [[0.0, 0.0], [0.05, 0.0], [0.05, 0.05], [0.0, 0.05]],
            [[3.0, 1.0], [4.5, 1.4], [4.0, 2.0], [3.1, 2.8]],
        ]
    }

    #[test]
    fn gauss_constant_is_one_over_sqrt3() {
        assert_eq!(G, 1.0 / 3f64.sqrt());
    }

    #[test]
    fn shape_functions_partition_unity() {
        let mut s = 1u64;
        for _ in 0..1000 {
            let xi = [2.0 * rng(&mut s) - 1.0, 2.0 * rng(&mut s) - 1.0];
            let n = shape(xi);
            assert!((n.iter().sum::<f64>() - 1.0).abs() < 1e-14);
            let dn = shape_derivatives(xi);
            assert!(dn.iter().map(|d| d[0]).sum::<f64>().abs() < 1e-14);
            assert!(dn.iter().map(|d| d[1]).sum::<f64>().abs() < 1e-14);
            // derivatives against central finite differences
            let h = 1e-6;
            for k in 0..2 {
                let mut p = xi;
                let mut m = xi;
                p[k] += h;
                m[k] -= h;
                let (np, nm) = (shape(p), shape(m));
                for a in 0..4 {
                    assert!(((np[a] - nm[a]) / (2.0 * h) - dn[a][k]).abs() < 1e-9);
                }
            }
        }
        // Kronecker property at the nodes
        for (a, xa) in NODE_XI.iter().enumerate() {
            let n = shape(*xa);
            for (b, nb) in n.iter().enumerate() {
                assert_eq!(*nb, if a == b { 1.0 } else { 0.0 });
            }
        }
    }

    #[test]
    fn stiffness_symmetric_with_three_rigid_modes() {
        for q in distorted() {
            let k = stiffness(&q, &concrete()).unwrap();
            let m = DMatrix::from_fn(8, 8, |r, c| k[r][c]);
            let kmax = m.amax();
            assert!((&m - m.transpose()).amax() <= 1e-14 * kmax);
            let eig = SymmetricEigen::new(m).eigenvalues;
            let mut ev: Vec<f64> = eig.iter().copied().collect();
            ev.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let top = ev[7];
            for (i, e) in ev.iter().enumerate() {
                if i < 3 {
                    assert!(e.abs() < 1e-10 * top, "rigid eigenvalue {e} vs {top}");
                } else {
                    assert!(*e > 1e-4 * top, "eigenvalue {i} = {e} too small");
                }
            }
            // rigid translation and rotation give zero force
            let c = q
                .iter()
                .fold([0.0; 2], |s, p| [s[0] + p[0] / 4.0, s[1] + p[1] / 4.0]);
            let rigid = [
                [1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0],
                [0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0],
                {
                    let mut r = [0.0; 8];
                    for a in 0..4 {
                        r[2 * a] = -(q[a][1] - c[1]);
                        r[2 * a + 1] = q[a][0] - c[0];
                    }
                    r
                },
            ];
            for u in rigid {
                for row in &k {
                    let f: f64 = row.iter().zip(&u).map(|(a, b)| a * b).sum();
                    assert!(f.abs() < 1e-12 * kmax);
                }
            }
        }
    }

    #[test]
    fn rectangle_stiffness_matches_closed_form_entry() {
        // Square a×a, plane stress: K_11 = E t (3 − ν)/(6(1 − ν²))·... for a square the
        // closed form (full integration) is K_11 = E t/(1−ν²)·(1/2 − ν/6)·... check via the
        // energy of a uniform strain instead: W = ½ εᵀ D ε · A t.
        let q: Quad = [[0.0, 0.0], [0.3, 0.0], [0.3, 0.2], [0.0, 0.2]];
        let mat = concrete();
        let k = stiffness(&q, &mat).unwrap();
        let eps = [1e-3, -2e-4, 5e-4];
        let mut u = [0.0; 8];
        for a in 0..4 {
            let [x, y] = q[a];
            u[2 * a] = eps[0] * x + 0.5 * eps[2] * y;
            u[2 * a + 1] = eps[1] * y + 0.5 * eps[2] * x;
        }
        let mut w = 0.0;
        for r in 0..8 {
            for c in 0..8 {
                w += 0.5 * u[r] * k[r][c] * u[c];
            }
        }
        let s = stress(&mat, eps);
        let w_exact = 0.5 * (s[0] * eps[0] + s[1] * eps[1] + s[2] * eps[2]) * 0.06 * 0.2;
        assert!((w - w_exact).abs() < 1e-12 * w_exact);
    }

    #[test]
    fn inverse_map_recovers_interior_points() {
        let mut s = 7u64;
        for q in distorted() {
            for _ in 0..500 {
                let xi = [2.0 * rng(&mut s) - 1.0, 2.0 * rng(&mut s) - 1.0];
                let p = map(&q, xi);
                let back = inverse_map(&q, p).unwrap();
                assert!((back[0] - xi[0]).abs() < 1e-12 && (back[1] - xi[1]).abs() < 1e-12);
                let loc = locate(&q, p, 1e-9).unwrap();
                assert!((loc[0] - xi[0]).abs() < 1e-12 && (loc[1] - xi[1]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn inverse_map_rectangle_closed_form_and_outside() {
        let q: Quad = [[0.1, 0.05], [0.15, 0.05], [0.15, 0.1], [0.1, 0.1]];
        let p = [0.101, 0.083];
        let xi = inverse_map(&q, p).unwrap();
        let exact = [(2.0 * p[0] - 0.25) / 0.05, (2.0 * p[1] - 0.15) / 0.05];
        assert!((xi[0] - exact[0]).abs() < 1e-12 && (xi[1] - exact[1]).abs() < 1e-12);
        assert!(locate(&q, [0.16, 0.07], 1e-9).is_none());
        assert!(locate(&q, [0.125, 0.1 + 1e-13], 1e-9).is_some());
        assert!(locate(&q, [f64::NAN, 0.07], 1e-9).is_none());
        // on a corner
        let c = locate(&q, [0.15, 0.1], 1e-9).unwrap();
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mass_area_and_errors() {
        for q in distorted() {
            let m = lumped_mass(&q, 2400.0, 0.2).unwrap();
            let total: f64 = m.iter().sum();
            assert!((total - 2400.0 * 0.2 * area(&q)).abs() < 1e-12 * total);
        }
        let sq: Quad = [[0.0, 0.0], [0.1, 0.0], [0.1, 0.05], [0.0, 0.05]];
        let m = lumped_mass(&sq, 2400.0, 0.2).unwrap();
        for ma in m {
            assert!((ma - 2400.0 * 0.2 * 0.005 / 4.0).abs() < 1e-14);
        }
        assert!(lumped_mass(&sq, -1.0, 0.2).is_err());
        assert!(lumped_mass(&sq, f64::NAN, 0.2).is_err());
        let cw: Quad = [sq[0], sq[3], sq[2], sq[1]];
        assert!(area(&cw) < 0.0);
        assert!(matches!(stiffness(&cw, &concrete()), Err(Error::Mesh(_))));
        let mut bad = concrete();
        bad.poissons_ratio = 0.5;
        assert!(stiffness(&sq, &bad).is_err());
        bad.poissons_ratio = f64::NAN;
        assert!(bad.validate().is_err());
    }

    #[test]
    fn strains_of_linear_field_are_exact() {
        let q = distorted()[0];
        let eps = [3e-4, -1e-4, 2e-4];
        let mut de = [0.0; 8];
        for a in 0..4 {
            let [x, y] = q[a];
            de[2 * a] = 1e-5 + eps[0] * x + 0.3 * eps[2] * y;
            de[2 * a + 1] = -2e-5 + eps[1] * y + 0.7 * eps[2] * x;
        }
        for e in gauss_strains(&q, &de).unwrap() {
            for k in 0..3 {
                assert!((e[k] - eps[k]).abs() < 1e-16);
            }
        }
    }

    #[test]
    fn principal_strain() {
        // uniaxial
        assert!((max_principal_strain([1e-4, 0.0, 0.0]) - 1e-4).abs() < 1e-20);
        // pure shear γ: ε1 = γ/2
        assert!((max_principal_strain([0.0, 0.0, 2e-4]) - 1e-4).abs() < 1e-20);
        // rotated uniaxial strain ε along 30°: εxx = ε c², εyy = ε s², γ = 2 ε s c
        let (e, th) = (5e-5f64, 30f64.to_radians());
        let (c, s) = (th.cos(), th.sin());
        let v = max_principal_strain([e * c * c, e * s * s, 2.0 * e * s * c]);
        assert!((v - e).abs() < 1e-18);
    }

    /// Plane strain (ε_zz = 0): a stress σ along x alone has ε_xx = σ(1−ν²)/E and
    /// ε_yy = −σν(1+ν)/E (Hooke's law with σ_zz = ν σ); D maps them back to (σ, 0, 0), and its
    /// shear modulus is G = E/(2(1+ν)), the same as in plane stress.
    #[test]
    fn plane_strain_d_is_hookes_law_with_no_out_of_plane_strain() {
        for nu in [0.0, 0.2, 0.3, 0.45] {
            let mat = Elastic2d {
                youngs_modulus: 30e9,
                poissons_ratio: nu,
                thickness: 1.0,
                plane: Plane::Strain,
            };
            let (e, sig) = (mat.youngs_modulus, 2e6);
            let eps = [sig * (1.0 - nu * nu) / e, -sig * nu * (1.0 + nu) / e, 0.0];
            let s = stress(&mat, eps);
            assert!((s[0] - sig).abs() < 1e-9 * sig, "{nu}: {s:?}");
            assert!(s[1].abs() < 1e-9 * sig, "{nu}: {s:?}");
            let g = e / (2.0 * (1.0 + nu));
            assert!((mat.d_matrix()[2][2] - g).abs() < 1e-12 * g);
            let ps = Elastic2d {
                plane: Plane::Stress,
                ..mat
            };
            assert!((ps.d_matrix()[2][2] - g).abs() < 1e-12 * g);
            // the direct formula E(1−ν)/((1+ν)(1−2ν)) for D_11
            let d11 = e * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu));
            assert!((mat.d_matrix()[0][0] - d11).abs() < 1e-12 * d11);
        }
    }

    #[test]
    fn principal_stress() {
        let mat = concrete();
        let (e_mod, nu) = (mat.youngs_modulus, mat.poissons_ratio);
        // uniaxial stress σ: ε = (σ/E, −ν σ/E, 0) gives σ1 = σ
        let sig = 3.5e6;
        let v = max_principal_stress(&mat, [sig / e_mod, -nu * sig / e_mod, 0.0]);
        assert!((v - sig).abs() < 1e-9 * sig);
        // the same stress along 30°: the strain tensor rotated, σ1 unchanged
        let (th, ex, ey) = (30f64.to_radians(), sig / e_mod, -nu * sig / e_mod);
        let (c, s) = (th.cos(), th.sin());
        let rot = [
            ex * c * c + ey * s * s,
            ex * s * s + ey * c * c,
            2.0 * (ex - ey) * s * c,
        ];
        assert!((max_principal_stress(&mat, rot) - sig).abs() < 1e-9 * sig);
        // pure shear τ (γ = τ/G): σ1 = τ
        let g = e_mod / (2.0 * (1.0 + nu));
        assert!((max_principal_stress(&mat, [0.0, 0.0, 1e6 / g]) - 1e6).abs() < 1e-3);
    }
}
