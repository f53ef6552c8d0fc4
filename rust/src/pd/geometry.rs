//! Small geometry helpers of the PD engine: point-in-quad with natural coordinates (docs/physics.md
//! §4.4) and the thickened pre-crack (docs/design.md §4.2, docs/physics.md §8.2).
//!
//! The point-in-quad code is private to `pd` so that `pd` builds independently of the FE module;
//! it follows the same §4.4 rules as `fe::q4::locate` (Newton from ξ = 0, accept |ξ|,|η| ≤ 1 + tol).

/// Node coordinates of a Q4 element, counter-clockwise (identical to `fe::q4::Quad`).
pub type Quad = [[f64; 2]; 4];

/// Bilinear map x(ξ) of a Q4 (§4.1).
fn map(q: &Quad, xi: [f64; 2]) -> [f64; 2] {
    let n = [
        0.25 * (1.0 - xi[0]) * (1.0 - xi[1]),
        0.25 * (1.0 + xi[0]) * (1.0 - xi[1]),
        0.25 * (1.0 + xi[0]) * (1.0 + xi[1]),
        0.25 * (1.0 - xi[0]) * (1.0 + xi[1]),
    ];
    let mut x = [0.0; 2];
    for a in 0..4 {
        x[0] += n[a] * q[a][0];
        x[1] += n[a] * q[a][1];
    }
    x
}

/// Natural coordinates of p in quad q when |ξ|, |η| ≤ 1 + tol (Newton, §4.4), else `None`.
pub(crate) fn locate(q: &Quad, p: [f64; 2], tol: f64) -> Option<[f64; 2]> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for v in q {
        for d in 0..2 {
            lo[d] = lo[d].min(v[d]);
            hi[d] = hi[d].max(v[d]);
        }
    }
    let size = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    if !(size.is_finite() && size > 0.0) {
        return None;
    }
    let m = tol * size + 1e-14 * size;
    if p[0] < lo[0] - m || p[0] > hi[0] + m || p[1] < lo[1] - m || p[1] > hi[1] + m {
        return None;
    }
    let mut xi = [0.0f64; 2];
    let mut converged = false;
    for _ in 0..50 {
        let x = map(q, xi);
        let r = [x[0] - p[0], x[1] - p[1]];
        let dn = [
            [-0.25 * (1.0 - xi[1]), -0.25 * (1.0 - xi[0])],
            [0.25 * (1.0 - xi[1]), -0.25 * (1.0 + xi[0])],
            [0.25 * (1.0 + xi[1]), 0.25 * (1.0 + xi[0])],
            [-0.25 * (1.0 + xi[1]), 0.25 * (1.0 - xi[0])],
        ];
        let (mut a, mut b, mut c, mut d) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..4 {
            a += q[k][0] * dn[k][0];
            b += q[k][0] * dn[k][1];
            c += q[k][1] * dn[k][0];
            d += q[k][1] * dn[k][1];
        }
        let det = a * d - b * c;
        if !det.is_finite() || det == 0.0 {
            return None;
        }
        let dxi = [(d * r[0] - b * r[1]) / det, (-c * r[0] + a * r[1]) / det];
        xi[0] -= dxi[0];
        xi[1] -= dxi[1];
        if !(xi[0].abs() < 1e8 && xi[1].abs() < 1e8) {
            return None;
        }
        if dxi[0].hypot(dxi[1]) < 1e-12 {
            converged = true;
            break;
        }
    }
    if !converged {
        let x = map(q, xi);
        if (x[0] - p[0]).hypot(x[1] - p[1]) > 1e-12 * size {
            return None;
        }
    }
    let lim = 1.0 + tol;
    (xi[0].abs() <= lim && xi[1].abs() <= lim).then_some(xi)
}

/// A straight pre-crack (notch) segment with optional width (docs/design.md §4.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Precrack {
    /// Start point (m).
    pub from: [f64; 2],
    /// End point (m).
    pub to: [f64; 2],
    /// Width (m): particles within width/2 of the segment are removed; 0 = a line.
    pub width: f64,
}

/// The thickened notch as a rectangle in local coordinates: along ∈ [0, len], |across| ≤ half.
pub(crate) struct Notch {
    a: [f64; 2],
    t: [f64; 2],
    len: f64,
    half: f64,
    /// Absolute tolerance on the rectangle (m).
    eps: f64,
}

impl Notch {
    /// Local frame of a pre-crack; `None` for a degenerate (zero-length or non-finite) one.
    pub(crate) fn new(p: &Precrack, spacing: f64) -> Option<Notch> {
        let d = [p.to[0] - p.from[0], p.to[1] - p.from[1]];
        let len = d[0].hypot(d[1]);
        if !(len.is_finite() && len > 0.0 && p.width.is_finite() && p.width >= 0.0) {
            return None;
        }
        Some(Notch {
            a: p.from,
            t: [d[0] / len, d[1] / len],
            len,
            half: 0.5 * p.width,
            eps: 1e-9 * spacing,
        })
    }

    fn local(&self, x: [f64; 2]) -> [f64; 2] {
        let r = [x[0] - self.a[0], x[1] - self.a[1]];
        [
            r[0] * self.t[0] + r[1] * self.t[1],
            -r[0] * self.t[1] + r[1] * self.t[0],
        ]
    }

    /// A particle centre strictly inside the thickened notch (by more than the tolerance) is removed.
    pub(crate) fn removes(&self, x: [f64; 2]) -> bool {
        let l = self.local(x);
        l[0] > self.eps && l[0] < self.len - self.eps && l[1].abs() < self.half - self.eps
    }

    /// Whether the bond segment p→q crosses the thickened notch (docs/physics.md §8.2): for a width > 0
    /// the segment overlaps the rectangle's interior over a positive length (Liang–Barsky
    /// clipping); for a zero width it crosses the notch line strictly between its ends.
    pub(crate) fn cuts(&self, p: [f64; 2], q: [f64; 2]) -> bool {
        let (lp, lq) = (self.local(p), self.local(q));
        let d = [lq[0] - lp[0], lq[1] - lp[1]];
        if self.half <= self.eps {
            // Zero-width: strict sign change of `across`, crossing point strictly inside (0, len).
            if !((lp[1] < 0.0 && lq[1] > 0.0) || (lp[1] > 0.0 && lq[1] < 0.0)) {
                return false;
            }
            let tau = lp[1] / (lp[1] - lq[1]);
            let along = lp[0] + tau * d[0];
            return along > self.eps && along < self.len - self.eps;
        }
        // Clip τ ∈ [0, 1] against 0 ≤ along ≤ len and −half ≤ across ≤ half.
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let clips = [
            (-d[0], lp[0]),             // along ≥ 0
            (d[0], self.len - lp[0]),   // along ≤ len
            (-d[1], lp[1] + self.half), // across ≥ −half
            (d[1], self.half - lp[1]),  // across ≤ half
        ];
        for (pp, qq) in clips {
            if pp == 0.0 {
                if qq < 0.0 {
                    return false;
                }
            } else {
                let r = qq / pp;
                if pp < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        // Positive overlap length (not a mere touch of a corner or an edge).
        let seg = d[0].hypot(d[1]);
        (t1 - t0) * seg > self.eps
    }
}
