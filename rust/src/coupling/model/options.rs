//! The options of a coupled model: the analysis method, the early stop, and [`ModelOptions`]
//! with its defaults (docs/design.md §2, §4.2).

use crate::coupling::substructure::AdrMode;
use crate::deck_keys;
use crate::pd::{PdParams, Precrack};
use crate::{Error, Result};

/// The analysis method (deck `analysis.method`, docs/design.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// PD-NSM: elastic master + force corrector F~ = K_s D_s − R_s.
    Nsm,
    /// Conventional PD-FE coupling: PD region removed from the FE model, no K_s term (§6).
    PdFem,
    /// One PD body over the whole domain (reference).
    FullPd,
    /// The linear master alone.
    Fe,
}

impl Method {
    /// Parse a deck name.
    pub fn parse(s: &str) -> Result<Method> {
        match s {
            "nsm" => Ok(Method::Nsm),
            "pdfem" => Ok(Method::PdFem),
            "fullpd" => Ok(Method::FullPd),
            "fe" => Ok(Method::Fe),
            _ => Err(Error::InvalidInput(format!(
                "unknown method {s:?} (expected nsm, pdfem, fullpd or fe)"
            ))),
        }
    }

    /// The deck name.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Nsm => "nsm",
            Method::PdFem => "pdfem",
            Method::FullPd => "fullpd",
            Method::Fe => "fe",
        }
    }
}

/// How every PD substructure of NSM and PD-FEM answers a master step (deck
/// `peridynamics.solver`, docs/physics.md §5.7). Full PD has no master: its explicit scheme is
/// ADR whatever this says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solver {
    /// At static equilibrium with its embedded nodes, bonds broken and re-solved within the step
    /// ([`CondensedRegion`](crate::pd::CondensedRegion)).
    Equilibrium,
    /// The paper's ADR iterations ([`AdrMode`]).
    Adr,
}

impl Solver {
    /// Parse a deck name.
    pub fn parse(s: &str) -> Result<Solver> {
        match s {
            "equilibrium" => Ok(Solver::Equilibrium),
            "adr" => Ok(Solver::Adr),
            _ => Err(Error::InvalidInput(format!(
                "unknown solver {s:?} (expected {})",
                deck_keys::choices_text("peridynamics.solver")
            ))),
        }
    }

    /// The deck name.
    pub fn name(&self) -> &'static str {
        match self {
            Solver::Equilibrium => "equilibrium",
            Solver::Adr => "adr",
        }
    }
}

/// How the model advances (deck `analysis.scheme`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    /// The master by central differences, one master step at a time (docs/physics.md §5.2, §5.4).
    Explicit,
    /// Static equilibrium of the whole model at load levels `level_steps` master steps apart,
    /// bonds broken and re-solved at each level (docs/physics.md §5.8).
    Quasistatic,
}

impl Scheme {
    /// Parse a deck name.
    pub fn parse(s: &str) -> Result<Scheme> {
        match s {
            "explicit" => Ok(Scheme::Explicit),
            "quasistatic" => Ok(Scheme::Quasistatic),
            _ => Err(Error::InvalidInput(format!(
                "unknown scheme {s:?} (expected {})",
                deck_keys::choices_text("analysis.scheme")
            ))),
        }
    }

    /// The deck name.
    pub fn name(&self) -> &'static str {
        match self {
            Scheme::Explicit => "explicit",
            Scheme::Quasistatic => "quasistatic",
        }
    }
}

/// When [`Model::advance`](super::Model::advance) stops early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopAt {
    /// At the through-crack (the paper's ultimate load), or at collapse if that comes first.
    ThroughCrack,
    /// At collapse (run-away displacement).
    Collapse,
    /// At the drop of the reaction below `stop_fraction` × its peak (displacement control).
    LoadDrop,
    /// Never early.
    MaxSteps,
}

impl Method {
    /// Whether the method has a PD body (nsm, pdfem, fullpd).
    pub fn is_pd(&self) -> bool {
        !matches!(self, Method::Fe)
    }
}

/// The substructure solver that runs for `method` in `scheme` when the deck asks for `solver`
/// (docs/physics.md §5.7, §5.8): the quasi-static scheme is always at equilibrium, full PD's
/// explicit scheme always ADR (it has no master to condense to), NSM and PD-FEM's explicit
/// scheme what was asked; None without PD. The one owner of the rule: the deck reads it
/// (`_core.effective_solver`, a warning when it overrides the key) and so does
/// [`Model::solver`](super::Model::solver).
pub fn effective_solver(method: Method, scheme: Scheme, solver: Solver) -> Option<Solver> {
    match (method, scheme) {
        (Method::Fe, _) => None,
        (_, Scheme::Quasistatic) => Some(Solver::Equilibrium),
        (Method::FullPd, Scheme::Explicit) => Some(Solver::Adr),
        _ => Some(solver),
    }
}

/// Why `scheme` cannot run `method`, or None: the quasi-static scheme needs a PD method. The one
/// owner of the rule (the deck's `analysis.scheme` check reads it, `_core.scheme_refusal`).
pub fn scheme_refusal(method: Method, scheme: Scheme) -> Option<&'static str> {
    (scheme == Scheme::Quasistatic && method == Method::Fe).then_some(
        "\"quasistatic\" needs a PD method (nsm, pdfem or fullpd): the fe master alone is \
         linear, its static solution needs no scheme",
    )
}

/// Why the first load cannot be controlled by an observation with `method` in `scheme`, or None
/// (docs/physics.md §5.10): fe only in the explicit scheme, full PD only in the quasi-static
/// scheme (its explicit step has no master to feed back on), and the explicit feedback needs damping > 0 (`damping`, when known:
/// an integral law on an undamped structure has no stable gain) and, with PD-FEM, the
/// equilibrium solver (its gain needs the PD region's static compliance; `solver` the one that
/// runs). The one owner of the rules: the deck's `load[0].control` check reads them
/// (`_core.control_refusal`), and so does the model when it is built.
pub fn control_refusal(
    method: Method,
    scheme: Scheme,
    damping: Option<f64>,
    solver: Option<Solver>,
) -> Option<&'static str> {
    let explicit = scheme == Scheme::Explicit;
    if method == Method::Fe && !explicit {
        return Some(
            "control by an observation with method fe is for the explicit scheme: the fe master \
             alone has no quasi-static scheme",
        );
    }
    if method == Method::FullPd && explicit {
        return Some(
            "control by an observation with method fullpd needs the quasi-static scheme \
             (analysis.scheme = \"quasistatic\"): the explicit full-PD step has no master to \
             feed back on",
        );
    }
    if explicit && damping.is_some_and(|a| a.is_nan() || a <= 0.0) {
        return Some(
            "control by an observation in the explicit scheme needs analysis.damping > 0: an \
             integral feedback on an undamped structure has no stable gain (docs/physics.md \
             §5.10)",
        );
    }
    if explicit && method == Method::PdFem && solver == Some(Solver::Adr) {
        return Some(
            "control by an observation with method pdfem in the explicit scheme needs \
             peridynamics.solver = \"equilibrium\" (the feedback's gain needs the PD region's \
             static compliance, docs/physics.md §5.10)",
        );
    }
    None
}

/// Options of a coupled model.
#[derive(Debug, Clone)]
pub struct ModelOptions {
    /// Method.
    pub method: Method,
    /// PD parameters (required unless `Fe`).
    pub pd: Option<PdParams>,
    /// The substructure solver.
    pub solver: Solver,
    /// Explicit or quasi-static.
    pub scheme: Scheme,
    /// Quasi-static scheme: master steps per load level (the deck's `record_every`).
    pub level_steps: u64,
    /// Equilibrium solver: per re-solve only bonds within this fraction of the largest s/s0 break.
    pub break_fraction: f64,
    /// ADR iterations per master step (`Solver::Adr`, and full PD).
    pub adr: AdrMode,
    /// Pre-cracks.
    pub precracks: Vec<Precrack>,
    /// Requested time step (s); default 0.9 × the coupled critical step.
    pub time_step: Option<f64>,
    /// Mass-proportional damping α (1/s); default 2·ω1.
    pub damping: Option<f64>,
    /// Damage at which a particle counts as cracked (docs/design.md §4.2).
    pub crack_damage: f64,
    /// Collapse when the loaded displacement exceeds this × its linear-elastic value.
    pub collapse_factor: f64,
    /// Displacement control: the load has dropped when the reaction falls below this × its
    /// peak (docs/physics.md §5.9).
    pub stop_fraction: f64,
    /// Worker threads (0: one per available core).
    pub threads: usize,
    /// Verification mode (docs/physics.md §5.1): every substructure answers with its own elements'
    /// linear response R_s = K_s D_s instead of PD, so the corrector must cancel exactly and the
    /// run must reproduce the `fe` one.
    pub linear_substructures: bool,
    /// The quasi-static scheme with adaptive growth (`crack_detection.growth`): a level pauses
    /// when damage reaches a collar not reached before, for the run loop to grow the region
    /// and solve the level again (docs/physics.md §5.8, "Growth within a level").
    pub pause_at_collar: bool,
}

impl Default for ModelOptions {
    fn default() -> Self {
        ModelOptions {
            method: Method::Fe,
            pd: None,
            solver: Solver::parse(deck_keys::default_str("peridynamics.solver"))
                .expect("the table's default solver parses"),
            break_fraction: deck_keys::default_f64("peridynamics.break_fraction"),
            scheme: Scheme::Explicit,
            level_steps: deck_keys::default_usize("analysis.record_every") as u64,
            adr: AdrMode::Fixed(deck_keys::default_usize("peridynamics.adr_iterations")),
            precracks: Vec::new(),
            time_step: None,
            damping: None,
            crack_damage: deck_keys::default_f64("analysis.crack_damage"),
            collapse_factor: deck_keys::default_f64("analysis.collapse_factor"),
            stop_fraction: deck_keys::default_f64("analysis.stop_fraction"),
            threads: 0,
            linear_substructures: false,
            pause_at_collar: false,
        }
    }
}

impl ModelOptions {
    /// Refuse options that no model can run with, before anything is built: the crack damage
    /// threshold, the collapse factor and the ADR iteration count and tolerance, each against its
    /// range in the deck-key table ([`deck_keys`], the one owner of the ranges). The damping is
    /// checked by [`Model::new`], whose default depends on the master.
    ///
    /// [`Model::new`]: super::Model::new
    pub(super) fn validate(&self) -> Result<()> {
        check_range("analysis.crack_damage", "crack_damage", self.crack_damage)?;
        check_range(
            "analysis.collapse_factor",
            "collapse_factor",
            self.collapse_factor,
        )?;
        check_range(
            "analysis.stop_fraction",
            "stop_fraction",
            self.stop_fraction,
        )?;
        check_range(
            "peridynamics.break_fraction",
            "break_fraction",
            self.break_fraction,
        )?;
        if let Some(why) = scheme_refusal(self.method, self.scheme) {
            return Err(Error::InvalidInput(format!("analysis.scheme = {why}")));
        }
        if self.level_steps == 0 {
            return Err(Error::InvalidInput(
                "the quasi-static scheme needs at least one master step per level (record_every)"
                    .into(),
            ));
        }
        match self.adr {
            AdrMode::Fixed(n) => {
                check_range("peridynamics.adr_iterations", "adr_iterations", n as f64)?
            }
            AdrMode::Tolerance {
                tol,
                max_iterations,
            } => {
                check_range("peridynamics.adr_tolerance", "adr_tolerance", tol)?;
                check_range(
                    "peridynamics.adr_max_iterations",
                    "adr_max_iterations",
                    max_iterations as f64,
                )?;
            }
        }
        Ok(())
    }
}

/// `Err(InvalidInput)` naming `name`, its range and `v` unless `v` lies in the range of the deck
/// key `path` (a NaN lies in no range).
fn check_range(path: &str, name: &str, v: f64) -> Result<()> {
    let key = deck_keys::deck_key(path).expect("every option has a deck key");
    if key.in_range(v) && !v.is_nan() {
        return Ok(());
    }
    let range = key.range_text();
    let verb = if range.starts_with(['(', '[']) {
        "be in"
    } else {
        "be"
    };
    Err(Error::InvalidInput(format!(
        "{name} must {verb} {range}, got {v}"
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_effective_solver_is_equilibrium_when_quasistatic_and_adr_for_explicit_full_pd() {
        use Method::*;
        use Scheme::*;
        use Solver::*;
        for s in [Equilibrium, Adr] {
            assert_eq!(effective_solver(Fe, Explicit, s), None);
            assert_eq!(effective_solver(Nsm, Quasistatic, s), Some(Equilibrium));
            assert_eq!(effective_solver(FullPd, Quasistatic, s), Some(Equilibrium));
            assert_eq!(effective_solver(FullPd, Explicit, s), Some(Adr));
            assert_eq!(effective_solver(Nsm, Explicit, s), Some(s));
            assert_eq!(effective_solver(PdFem, Explicit, s), Some(s));
        }
        assert!(scheme_refusal(Fe, Quasistatic).is_some());
        assert!(
            scheme_refusal(Fe, Explicit).is_none() && scheme_refusal(Nsm, Quasistatic).is_none()
        );
        assert!(control_refusal(FullPd, Explicit, None, Some(Adr))
            .unwrap()
            .contains("fullpd"));
        assert!(control_refusal(FullPd, Quasistatic, Some(0.0), Some(Equilibrium)).is_none());
        assert!(control_refusal(Nsm, Explicit, Some(0.0), Some(Adr))
            .unwrap()
            .contains("damping"));
        assert!(control_refusal(Nsm, Explicit, Some(f64::NAN), Some(Adr)).is_some());
        assert!(control_refusal(Nsm, Explicit, Some(1.0), Some(Adr)).is_none());
        assert!(control_refusal(PdFem, Explicit, None, Some(Adr))
            .unwrap()
            .contains("pdfem"));
        assert!(control_refusal(PdFem, Explicit, None, Some(Equilibrium)).is_none());
    }

    fn refused(o: ModelOptions) -> String {
        match o.validate() {
            Err(Error::InvalidInput(m)) => m,
            r => panic!("expected InvalidInput, got {r:?}"),
        }
    }

    #[test]
    fn validate_takes_its_ranges_from_the_deck_key_table() {
        assert!(ModelOptions::default().validate().is_ok());
        let with = |f: fn(&mut ModelOptions)| {
            let mut o = ModelOptions::default();
            f(&mut o);
            o
        };
        assert!(with(|o| o.crack_damage = 1.0).validate().is_ok()); // (0, 1]: 1 is allowed
        assert_eq!(
            refused(with(|o| o.crack_damage = 0.0)),
            "crack_damage must be in (0, 1], got 0"
        );
        assert!(refused(with(|o| o.crack_damage = f64::NAN)).starts_with("crack_damage"));
        assert_eq!(
            refused(with(|o| o.collapse_factor = 1.0)),
            "collapse_factor must be > 1, got 1"
        );
        assert!(refused(with(|o| o.adr = AdrMode::Fixed(0)))
            .starts_with("adr_iterations must be in [1,"));
        let tol = |t: f64| {
            ModelOptions {
                adr: AdrMode::Tolerance {
                    tol: t,
                    max_iterations: 10,
                },
                ..ModelOptions::default()
            }
            .validate()
        };
        assert!(tol(1e-3).is_ok());
        assert!(tol(1.0).is_err() && tol(0.0).is_err() && tol(f64::INFINITY).is_err());
    }
}
