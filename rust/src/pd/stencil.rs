//! The half stencil of a body's bonds: the offsets (a, b) of the unique bonds of a particle
//! lattice with their per-offset constants (docs/physics.md §1.1, §1.3).

use super::params::PdParams;

/// Half stencil of unique-bond offsets (a, b): b > 0, or b = 0 and a > 0.
#[derive(Debug, Clone)]
pub(super) struct Stencil {
    pub(super) a: Vec<isize>,
    pub(super) b: Vec<usize>,
    pub(super) xi: Vec<[f64; 2]>,
    pub(super) len: Vec<f64>,
    pub(super) inv_len: Vec<f64>,
    /// Slot shift b·w + a per offset (set once the lattice width is known).
    pub(super) off: Vec<usize>,
    /// c0 g β A per offset (N/m³ per unit stretch, before the surface factor).
    pub(super) cba: Vec<f64>,
    /// β A per offset (damage weights).
    pub(super) ba: Vec<f64>,
}

/// Half stencil with per-offset constants (§1.3 discretisation: offsets with c(|ξ|) = 0 are left out).
pub(super) fn build_stencil(p: &PdParams, pad: usize) -> Stencil {
    let dx = p.spacing;
    let mut st = Stencil {
        a: vec![],
        b: vec![],
        xi: vec![],
        len: vec![],
        inv_len: vec![],
        off: vec![],
        cba: vec![],
        ba: vec![],
    };
    let r = pad as isize;
    for b in 0..=r {
        for a in -r..=r {
            if b == 0 && a <= 0 {
                continue;
            }
            let xi = [a as f64 * dx, b as f64 * dx];
            let len = xi[0].hypot(xi[1]);
            let c = p.micromodulus_at(len);
            let beta = p.beta(len);
            if len > p.horizon * (1.0 + 1e-9) || c == 0.0 || beta == 0.0 {
                continue;
            }
            st.a.push(a);
            st.b.push(b as usize);
            st.xi.push(xi);
            st.len.push(len);
            st.inv_len.push(1.0 / len);
            st.cba.push(c * beta * dx * dx);
            st.ba.push(beta * dx * dx);
        }
    }
    st
}
