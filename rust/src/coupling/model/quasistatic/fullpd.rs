//! Full PD's level (docs/physics.md §5.8, §5.10–5.11): the load columns' magnitudes, the unknown
//! ones (plates, the controlled load) solved by Newton with faer's LU, the body's region.

use faer::linalg::solvers::Solve;
use faer::Mat;

use super::level::{FullPdLevel, Level};
use crate::coupling::model::{Method, Model};
use crate::pd::equilibrium::Columns;
use crate::pd::{CondensedRegion, RegionLog};
use crate::{Error, Result};

/// x of the small dense system a x = b (full PD's unknown column magnitudes: a plate's
/// displacement, the controlled force) by faer's LU with partial pivoting; None if it is
/// singular (a pivot below 1e-14 of the largest entry of `a`) or x is not finite.
fn solve_small(a: &Mat<f64>, b: &[f64]) -> Option<Vec<f64>> {
    let m = b.len();
    let scale = (0..m)
        .flat_map(|i| (0..m).map(move |j| (i, j)))
        .fold(0.0f64, |s, (i, j)| s.max(a[(i, j)].abs()));
    let lu = a.partial_piv_lu();
    let u = lu.U();
    if (0..m).any(|k| {
        let pivot = u[(k, k)].abs();
        pivot.is_nan() || pivot <= 1e-14 * scale
    }) {
        return None;
    }
    let x = lu.solve(Mat::from_fn(m, 1, |i, _| b[i]));
    let x: Vec<f64> = (0..m).map(|i| x[(i, 0)]).collect();
    x.iter().all(|v| v.is_finite()).then_some(x)
}

impl Model {
    /// A level of full PD at the load of step `n`: the magnitudes of its load columns, the
    /// unknown ones (plates, the controlled load) starting from 0 at every level (affine
    /// constraints: one Newton step; the same start after a restart, so the same bits), and the
    /// body's external forces at them.
    pub(super) fn fullpd_level(&mut self, n: u64) -> Result<Level> {
        let mut lam = self.master.load_magnitudes(n);
        let unknowns = self.fullpd_unknowns();
        for &k in &unknowns {
            lam[k] = 0.0;
        }
        let force = self.fullpd_force_of(&lam);
        self.subs[0].body_mut().set_external_forces(&force)?;
        Ok(Level::FullPd(FullPdLevel { lam, unknowns }))
    }

    /// Full PD's loads whose column magnitude a level solves for (docs/physics.md §5.10,
    /// §5.11): every plate under a force (its common displacement) and, under observation
    /// control, the first load (its force, or its plate's displacement).
    pub(super) fn fullpd_unknowns(&self) -> Vec<usize> {
        let loads = self.master.loads();
        let controlled = self.master.is_observation_controlled();
        (0..loads.len())
            .filter(|&k| {
                let l = &loads[k];
                (l.plate && !l.is_displacement()) || (k == 0 && controlled)
            })
            .collect()
    }

    /// The constraints of the unknown column magnitudes `lam[k]`, k in `unknowns`, at the
    /// region's current factor: a plate's holding forces summed along its direction minus the
    /// load's force at step `n`, the observation minus the ramp at `n` (for the controlled first
    /// load). The body is written at `lam`.
    pub(super) fn fullpd_constraints(
        &mut self,
        n: u64,
        unknowns: &[usize],
        lam: &[f64],
    ) -> Result<Vec<f64>> {
        {
            let (body, region) = self.subs[0].body_and_region();
            region
                .expect("full PD quasi-static region")
                .write(body, lam);
        }
        let held = crate::pd::equilibrium::linear_held_reactions(self.subs[0].body())?;
        let loads = self.fullpd.as_ref().expect("full PD loads");
        let mut c = Vec::with_capacity(unknowns.len());
        for &k in unknowns {
            let l = &self.master.loads()[k];
            let observation = self.master.observation().filter(|_| k == 0);
            if let Some(obs) = observation {
                c.push(self.observe(obs)? - l.magnitude(n));
            } else {
                let h = loads
                    .held_loads
                    .iter()
                    .find(|h| h.load == k)
                    .expect("a plate's particles");
                let r: f64 = h.sign * h.particles.iter().map(|&p| held[p][h.comp]).sum::<f64>();
                c.push(r - l.magnitude(n));
            }
        }
        Ok(c)
    }

    /// Solve the unknown column magnitudes of a full-PD level (module docs; docs/physics.md
    /// §5.10–5.11): Newton on [`Model::fullpd_constraints`] with the Jacobian from one
    /// perturbation per unknown (1 µm for a plate's displacement, 1 N for a force), until every
    /// constraint holds to 1e-12 of its scale; the reactions are affine in the magnitudes (one
    /// step), a gauge to second order. Under observation control the master's controlled force
    /// is set (the first load's force, or its plate's reaction). A Jacobian that is singular
    /// (a plate or a gauge that no longer responds: the body came apart) is a mechanism.
    pub(super) fn fullpd_solve_unknowns(
        &mut self,
        n: u64,
        unknowns: &[usize],
        lam: &mut [f64],
    ) -> Result<()> {
        let m = unknowns.len();
        let step: Vec<f64> = unknowns
            .iter()
            .map(|&k| {
                let l = &self.master.loads()[k];
                if l.plate {
                    1e-6
                } else {
                    1.0
                }
            })
            .collect();
        let scale: Vec<f64> = unknowns
            .iter()
            .map(|&k| {
                self.master.loads()[k]
                    .magnitude(n)
                    .abs()
                    .max(f64::MIN_POSITIVE)
            })
            .collect();
        let mut c = self.fullpd_constraints(n, unknowns, lam)?;
        for _ in 0..6 {
            if c.iter().zip(&scale).all(|(v, s)| v.abs() <= 1e-12 * s) {
                break;
            }
            let mut jac = Mat::<f64>::zeros(m, m);
            for j in 0..m {
                let k = unknowns[j];
                let keep = lam[k];
                lam[k] = keep + step[j];
                let cj = self.fullpd_constraints(n, unknowns, lam)?;
                lam[k] = keep;
                for i in 0..m {
                    jac[(i, j)] = (cj[i] - c[i]) / step[j];
                }
            }
            let minus: Vec<f64> = c.iter().map(|v| -v).collect();
            let delta = solve_small(&jac, &minus).ok_or_else(|| Error::Mechanism {
                step: n,
                message: "full PD: a plate or the controlling gauge no longer responds (the \
                              system is not positive definite)"
                    .into(),
            })?;
            for (j, &k) in unknowns.iter().enumerate() {
                lam[k] += delta[j];
            }
            c = self.fullpd_constraints(n, unknowns, lam)?;
        }
        if self.master.is_observation_controlled() {
            let force = if self.master.loads()[0].plate {
                let held = crate::pd::equilibrium::linear_held_reactions(self.subs[0].body())?;
                let loads = self.fullpd.as_ref().expect("full PD loads");
                let h = loads
                    .held_loads
                    .iter()
                    .find(|h| h.load == 0)
                    .expect("a plate");
                h.sign * h.particles.iter().map(|&p| held[p][h.comp]).sum::<f64>()
            } else {
                lam[0]
            };
            self.master.set_controlled_force(force)?;
        }
        Ok(())
    }

    /// Full PD in the quasi-static scheme: the body's region with one load column per deck load
    /// (the load's force at unit magnitude, spread as [`Model::step_fullpd`] spreads it); `log`
    /// on restart.
    pub(in crate::coupling::model) fn equip_fullpd(
        &mut self,
        log: Option<&RegionLog>,
    ) -> Result<()> {
        if !self.is_quasistatic() || self.options.analysis.method() != Method::FullPd {
            return Ok(());
        }
        let m = self.master.n_loads();
        let columns: Vec<Vec<[f64; 2]>> = (0..m)
            .map(|k| {
                let mut lam = vec![0.0; m];
                lam[k] = 1.0;
                self.fullpd_force_of(&lam)
            })
            .collect();
        // A displacement-controlled load's column moves its held particles (§5.11).
        let held_cols: Vec<(usize, usize, usize, f64)> = self
            .fullpd
            .as_ref()
            .expect("full PD loads")
            .held_loads
            .iter()
            .flat_map(|h| h.particles.iter().map(|&p| (p, h.comp, h.load, h.sign)))
            .collect();
        let sub = &mut self.subs[0];
        let columns = Columns {
            held: held_cols,
            loads: columns,
            ..Columns::default()
        };
        let region = CondensedRegion::new(
            sub.body_mut(),
            columns,
            log.unwrap_or(&RegionLog::default()),
        )
        .map_err(|e| match e {
            Error::NoSymmetricLinearisation(_) => {
                crate::coupling::model::options::bond_factor_error(self.options.analysis)
            }
            e => e,
        })?;
        sub.set_region(region);
        Ok(())
    }
}
