//! The linearised PD substructure at static equilibrium, and its condensation to a superelement
//! (docs/physics.md §5.7).
//!
//! Between bond breaks a body's linearised bonds ([`LinearBonds`](super::LinearBonds): the pair force on `i` is
//! k (n·(u_j − u_i)) n) are a linear spring network. Its particle DOFs split by role (§5.3) into
//! free (f, the unknowns), embedded (e, prescribed by the master, u_e = N D_b) and fixed (u = 0 in
//! the coupled model; any prescribed value here). Static equilibrium of the free particles is
//!
//! ```text
//! K_ff u_f = f_ext − K_fe u_e − K_fx u_x,
//! ```
//!
//! solved here with a sparse LLᵀ factorisation of K_ff (faer). With the embedding N of the
//! embedded DOFs on a set of boundary columns D_b, the substructure condenses to
//! G = −K_ff⁻¹ K_fe N (u_f = G D_b) and S = Nᵀ (K_ee + K_ef G) N (the stiffness the region adds to
//! the master: the bond forces on the embedded particles sum to −S D_b), [`Superelement`].
//!
//! **Singular particles** (docs/physics.md §5.7, "A particle that loses its last bond"): a free
//! particle that no path of intact bonds ties to a prescribed particle (no bond left, or a
//! fragment cut loose) is *detached*: its DOFs leave the system and its displacement is left as
//! it is (it carries no force). A particle whose own bonds leave a direction without stiffness
//! (one bond, or collinear ones) gets a weak spring of [`WEAK_SPRING`] × the median diagonal of
//! K_ff in that direction only; if K_ff is still not positive definite, every free particle that
//! lost a bond gets it on both DOFs, the rule of the independent reference
//! `pdnsm_rs.quasistatic`. [`EquilibriumSolver::residuals`] measures the residual of the
//! equations *without* that spring, so its effect is visible, never hidden.
//!
//! **Broken bonds.** The solver is built from the body's intact bonds. After bonds break,
//! [`EquilibriumSolver::refactor`] re-reads them and refactors; it keeps the symbolic analysis
//! when the set of unknowns has not changed (the pattern holds every bond, intact or not). The
//! rank-1 updates of G and S between factorisations are [`CondensedRegion`]'s.
//!
//! `pd` knows nothing of the coupling: the embedding enters as a generic column basis
//! ([`EquilibriumSolver::condense`]).
//!
//! The solver by job (docs/physics.md §5.7–5.8, §1.7):
//!
//! - `partition`: the bonds read as springs, free/embedded/fixed/detached particles, hanging
//!   directions, the sparsity pattern;
//! - `factor`: K_ff assembled with its weak springs, factorised, its definiteness checked
//!   ([`EquilibriumSolver`]);
//! - `residuals`: the residuals of the free particles' equations and the held reactions of the
//!   linearised bonds;
//! - `superelement`: the condensation on boundary columns, G and S ([`Superelement`]);
//! - `region`: a region kept at equilibrium while bonds break ([`CondensedRegion`]), its
//!   columns (embedding and loads);
//! - `watch`: the exact failure watch, break and re-solve;
//! - `rank_one`: the Sherman–Morrison updates of a broken bond and their replay on restart;
//! - `secant`: softening bonds, the secant iteration and its Woodbury terms (§1.7);
//! - `detach`: a fresh factorisation and the particles it detaches.

mod detach;
#[cfg(test)]
mod direct;
mod factor;
mod partition;
mod rank_one;
mod region;
mod residuals;
mod secant;
mod superelement;
#[cfg(test)]
mod tests;
mod watch;

#[cfg(test)]
pub use direct::SecantStats;
pub use factor::{EquilibriumSolver, FactorStats, WeakSpring, WEAK_SPRING};
pub use partition::DofClass;
pub use rank_one::REFACTOR_AFTER;
pub use region::{Columns, CondensedRegion, CondensedStats, RegionLog};
pub use residuals::{linear_held_reactions, residuals, Residuals};
pub use secant::{SECANT_MAX_ROUNDS, SECANT_RANK_MAX, SECANT_TOL};
pub use superelement::Superelement;
