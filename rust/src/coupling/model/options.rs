//! The options of a coupled model: the analysis method, the early stop, and [`ModelOptions`]
//! with its defaults (docs/design.md §2, §4.2).

use crate::coupling::substructure::AdrMode;
use crate::deck_keys;
use crate::fe::Plane;
use crate::pd::{BondFactor, PdParams, Precrack, SurfaceCorrection};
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

/// How NSM and PD-FEM advance: explicitly, each substructure answering a master step with the
/// solver asked for, or quasi-static, every substructure at equilibrium (docs/physics.md §5.7,
/// §5.8).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stepping {
    /// The explicit scheme with the substructures' solver.
    Explicit(Solver),
    /// The quasi-static scheme: at equilibrium (the only solver that has a static state).
    Quasistatic,
}

/// The method with its scheme and the solver its PD runs: one variant per method, carrying what
/// that method can be asked for (docs/physics.md §5.7, §5.8). The one owner of which
/// combinations exist: the fe master alone has no quasi-static scheme (it is linear, its static
/// solution needs no scheme), full PD's explicit scheme is ADR (it has no master to condense
/// to), and the quasi-static scheme is always at equilibrium; what the deck asks beyond that
/// is overridden ([`Analysis::new`], which the deck reads through `_core.effective_solver_of`
/// to warn) or refused ([`Analysis::new`]'s error, `_core.scheme_refusal_of`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Analysis {
    /// The linear master alone, explicit.
    Fe,
    /// PD-NSM: elastic master + force corrector F~ = K_s D_s − R_s.
    Nsm(Stepping),
    /// Conventional PD-FE coupling: the PD region removed from the FE model, no K_s term (§6).
    PdFem(Stepping),
    /// One PD body over the whole domain: explicit (ADR) or quasi-static (at equilibrium).
    FullPd(Scheme),
}

impl Analysis {
    /// The analysis a deck's `analysis.method`, `analysis.scheme` and `peridynamics.solver`
    /// ask for: the solver is overridden where the method and scheme allow only one (see
    /// [`Analysis`]); `Err(InvalidInput)` naming `analysis.scheme` for fe in the quasi-static
    /// scheme ([`scheme_refusal`]).
    pub fn new(method: Method, scheme: Scheme, solver: Solver) -> Result<Analysis> {
        if let Some(why) = scheme_refusal(method, scheme) {
            return Err(Error::InvalidInput(format!("analysis.scheme = {why}")));
        }
        let stepping = match scheme {
            Scheme::Explicit => Stepping::Explicit(solver),
            Scheme::Quasistatic => Stepping::Quasistatic,
        };
        Ok(match method {
            Method::Fe => Analysis::Fe,
            Method::Nsm => Analysis::Nsm(stepping),
            Method::PdFem => Analysis::PdFem(stepping),
            Method::FullPd => Analysis::FullPd(scheme),
        })
    }

    /// The default solver of the deck-key table (`peridynamics.solver`).
    pub fn default_solver() -> Solver {
        Solver::parse(deck_keys::default_str("peridynamics.solver"))
            .expect("the table's default solver parses")
    }

    /// NSM or PD-FEM in the explicit scheme with `solver`, full PD or fe in the explicit scheme
    /// (a shorthand of [`Analysis::new`], which cannot fail in the explicit scheme).
    pub fn explicit(method: Method, solver: Solver) -> Analysis {
        Analysis::new(method, Scheme::Explicit, solver)
            .expect("every method has the explicit scheme")
    }

    /// `method` in the quasi-static scheme; `Err(InvalidInput)` for fe ([`scheme_refusal`]).
    pub fn quasistatic(method: Method) -> Result<Analysis> {
        // the solver is overridden (equilibrium) in the quasi-static scheme
        Analysis::new(method, Scheme::Quasistatic, Solver::Equilibrium)
    }

    /// The method.
    pub fn method(&self) -> Method {
        match self {
            Analysis::Fe => Method::Fe,
            Analysis::Nsm(_) => Method::Nsm,
            Analysis::PdFem(_) => Method::PdFem,
            Analysis::FullPd(_) => Method::FullPd,
        }
    }

    /// The scheme.
    pub fn scheme(&self) -> Scheme {
        match self {
            Analysis::Fe => Scheme::Explicit,
            Analysis::Nsm(s) | Analysis::PdFem(s) => match s {
                Stepping::Explicit(_) => Scheme::Explicit,
                Stepping::Quasistatic => Scheme::Quasistatic,
            },
            Analysis::FullPd(s) => *s,
        }
    }

    /// The substructure solver that runs (docs/physics.md §5.7, §5.8): what was asked for NSM
    /// and PD-FEM in the explicit scheme, equilibrium in the quasi-static scheme, ADR for full
    /// PD's explicit scheme; None without PD.
    pub fn solver(&self) -> Option<Solver> {
        match self {
            Analysis::Fe => None,
            Analysis::Nsm(Stepping::Explicit(s)) | Analysis::PdFem(Stepping::Explicit(s)) => {
                Some(*s)
            }
            Analysis::FullPd(Scheme::Explicit) => Some(Solver::Adr),
            _ => Some(Solver::Equilibrium),
        }
    }

    /// Whether this is the quasi-static scheme.
    pub fn is_quasistatic(&self) -> bool {
        self.scheme() == Scheme::Quasistatic
    }

    /// Why `method` cannot run in `plane`, or None: bond-based PD here is plane stress with ν = 1/3
    /// (docs/physics.md §1.2, §4.2), so plane strain runs with the fe master alone. The one owner of
    /// the rule: the deck's `material.plane` check reads it (`_core.plane_refusal_of`), and so does
    /// the binding when it builds a PD method's parameters.
    pub fn plane_refusal(method: Method, plane: Plane) -> Option<&'static str> {
        (plane == Plane::Strain && method != Method::Fe).then_some(
            "\"strain\" needs method fe: bond-based PD here is plane stress (nu = 1/3); use \
         plane = \"stress\" with a PD method",
        )
    }

    /// Why the first load cannot be controlled by an observation in this analysis with
    /// `damping` (None: not yet known), or None ([`control_refusal`]).
    pub fn control_refusal(&self, damping: Option<f64>) -> Option<&'static str> {
        control_refusal(self.method(), self.scheme(), damping, self.solver())
    }
}

/// Why the surface correction's bond factor `combination` cannot run in `analysis`, or None
/// (docs/physics.md §2.2, §5.7): the paper-literal factor (`peridynamics.bond_factor =
/// "paper"`) gives a bond two different factors, one per end, so the bond forces have no
/// symmetric linearisation and no solver at equilibrium can use it; ADR can. The text follows
/// the key's name. The one owner of the rule: `ModelOptions::validate`, the deck
/// (`_core.bond_factor_refusal_of`) and the errors of a region that meets the factor
/// ([`bond_factor_error`]) all read it.
pub fn bond_factor_refusal(analysis: Analysis, combination: BondFactor) -> Option<&'static str> {
    if combination != BondFactor::PaperLiteral || analysis.solver() != Some(Solver::Equilibrium) {
        return None;
    }
    Some(if analysis.is_quasistatic() {
        "\"paper\" has no symmetric linearisation, so the quasi-static scheme cannot use it: use \
         bond_factor = \"mo14\""
    } else {
        "\"paper\" has no symmetric linearisation, so the equilibrium solver cannot use it: use \
         bond_factor = \"mo14\", or solver = \"adr\""
    })
}

/// The error of [`bond_factor_refusal`] in `analysis`, naming the deck key, for the
/// [`Error::NoSymmetricLinearisation`] of a region built with the paper-literal factor.
pub fn bond_factor_error(analysis: Analysis) -> Error {
    let why = bond_factor_refusal(analysis, BondFactor::PaperLiteral)
        .unwrap_or("\"paper\" has no symmetric linearisation");
    Error::NoSymmetricLinearisation(format!("peridynamics.bond_factor = {why}"))
}

/// Why `scheme` cannot run `method`, or None: the quasi-static scheme needs a PD method. The
/// rule [`Analysis::new`] applies (the deck's `analysis.scheme` check reads it,
/// `_core.scheme_refusal_of`).
pub fn scheme_refusal(method: Method, scheme: Scheme) -> Option<&'static str> {
    (scheme == Scheme::Quasistatic && method == Method::Fe).then_some(
        "\"quasistatic\" needs a PD method (nsm, pdfem or fullpd): the fe master alone is \
         linear, its static solution needs no scheme",
    )
}

/// Why `method` cannot run in `plane`, or None: bond-based PD here is plane stress with ν = 1/3
/// (docs/physics.md §1.2, §4.2), so plane strain runs with the fe master alone. The one owner of
/// the rule: the deck's `material.plane` check reads it (`_core.plane_refusal_of`), and so does
/// the binding when it builds a PD method's parameters.
pub fn plane_refusal(method: Method, plane: Plane) -> Option<&'static str> {
    (plane == Plane::Strain && method != Method::Fe).then_some(
        "\"strain\" needs method fe: bond-based PD here is plane stress (nu = 1/3); use \
         plane = \"stress\" with a PD method",
    )
}

/// Why the first load cannot be controlled by an observation with `method` in `scheme`, or None
/// (docs/physics.md §5.10): fe only in the explicit scheme, full PD only in the quasi-static
/// scheme (its explicit step has no master to feed back on), and the explicit feedback needs
/// damping > 0 (`damping`, when known: an integral law on an undamped structure has no stable
/// gain) and, with PD-FEM, the equilibrium solver (its gain needs the PD region's static
/// compliance; `solver` the one that runs). The one owner of the rules: the deck's
/// `load[0].control` check reads them (`_core.control_refusal_of`), and so does the model when
/// it is built ([`Analysis::control_refusal`]).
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
    /// The method, its scheme and its substructures' solver.
    pub analysis: Analysis,
    /// PD parameters (required unless `Fe`).
    pub pd: Option<PdParams>,
    /// Quasi-static scheme: master steps per load level (the deck's `record_every`) with fixed
    /// levels.
    pub level_steps: u64,
    /// Quasi-static scheme: self-sized levels with this tolerance (`analysis.level_tolerance`,
    /// docs/physics.md §5.8 "Self-sized levels"); None: fixed levels of `level_steps`.
    pub level_tolerance: Option<f64>,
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
            analysis: Analysis::Fe,
            pd: None,
            break_fraction: deck_keys::default_f64("peridynamics.break_fraction"),
            level_steps: deck_keys::default_usize("analysis.record_every") as u64,
            level_tolerance: None,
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
        if let Some(SurfaceCorrection::Energy { combination, .. }) =
            self.pd.as_ref().map(|p| p.surface_correction)
        {
            if bond_factor_refusal(self.analysis, combination).is_some() {
                return Err(bond_factor_error(self.analysis));
            }
        }
        if self.level_steps == 0 {
            return Err(Error::InvalidInput(
                "the quasi-static scheme needs at least one master step per level (record_every)"
                    .into(),
            ));
        }
        if let Some(tol) = self.level_tolerance {
            check_range("analysis.level_tolerance", "level_tolerance", tol)?;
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
    fn the_analysis_runs_equilibrium_when_quasistatic_adr_for_explicit_full_pd_and_refuses_quasistatic_fe(
    ) {
        use Method::*;
        use Scheme::*;
        use Solver::*;
        let solver = |m, sc, s| Analysis::new(m, sc, s).map(|a| a.solver());
        for s in [Equilibrium, Adr] {
            assert_eq!(solver(Fe, Explicit, s).unwrap(), None);
            assert_eq!(solver(Nsm, Quasistatic, s).unwrap(), Some(Equilibrium));
            assert_eq!(solver(FullPd, Quasistatic, s).unwrap(), Some(Equilibrium));
            assert_eq!(solver(FullPd, Explicit, s).unwrap(), Some(Adr));
            assert_eq!(solver(Nsm, Explicit, s).unwrap(), Some(s));
            assert_eq!(solver(PdFem, Explicit, s).unwrap(), Some(s));
            // the deck's names come back from the analysis they build
            for m in [Fe, Nsm, PdFem, FullPd] {
                for sc in [Explicit, Quasistatic] {
                    if let Ok(a) = Analysis::new(m, sc, s) {
                        assert_eq!((a.method(), a.scheme()), (m, sc));
                    }
                }
            }
        }
        match Analysis::new(Fe, Quasistatic, Equilibrium) {
            Err(Error::InvalidInput(m)) => assert!(m.starts_with("analysis.scheme = ")),
            r => panic!("fe in the quasi-static scheme must be refused, got {r:?}"),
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

    #[test]
    fn the_paper_bond_factor_is_refused_wherever_a_solver_at_equilibrium_runs() {
        use Method::*;
        use Solver::*;
        let paper = BondFactor::PaperLiteral;
        let eq = Analysis::explicit(Nsm, Equilibrium);
        assert!(bond_factor_refusal(eq, paper)
            .unwrap()
            .contains("solver = \"adr\""));
        let qs = Analysis::quasistatic(PdFem).unwrap();
        assert!(bond_factor_refusal(qs, paper)
            .unwrap()
            .contains("quasi-static scheme"));
        for ok in [
            Analysis::explicit(Nsm, Adr),
            Analysis::explicit(FullPd, Equilibrium),
        ] {
            assert_eq!(bond_factor_refusal(ok, paper), None, "{ok:?}");
        }
        assert_eq!(bond_factor_refusal(eq, BondFactor::Mo14), None);
        let mut pd = PdParams::paper();
        pd.surface_correction = SurfaceCorrection::Energy {
            reference: crate::pd::SurfaceReference::BulkPd,
            combination: paper,
        };
        let o = ModelOptions {
            analysis: eq,
            pd: Some(pd),
            ..ModelOptions::default()
        };
        match o.validate() {
            Err(Error::NoSymmetricLinearisation(m)) => {
                assert!(m.starts_with("peridynamics.bond_factor = \"paper\""), "{m}")
            }
            r => panic!("expected the bond factor's refusal, got {r:?}"),
        }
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
