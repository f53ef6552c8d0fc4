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

/// When [`Model::advance`](super::Model::advance) stops early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopAt {
    /// At the through-crack (the paper's ultimate load), or at collapse if that comes first.
    ThroughCrack,
    /// At collapse (run-away displacement).
    Collapse,
    /// Never early.
    MaxSteps,
}

/// Options of a coupled model.
#[derive(Debug, Clone)]
pub struct ModelOptions {
    /// Method.
    pub method: Method,
    /// PD parameters (required unless `Fe`).
    pub pd: Option<PdParams>,
    /// ADR iterations per master step.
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
    /// Worker threads (0: one per available core).
    pub threads: usize,
    /// Verification mode (docs/physics.md §5.1): every substructure answers with its own elements'
    /// linear response R_s = K_s D_s instead of PD, so the corrector must cancel exactly and the
    /// run must reproduce the `fe` one.
    pub linear_substructures: bool,
}

impl Default for ModelOptions {
    fn default() -> Self {
        ModelOptions {
            method: Method::Fe,
            pd: None,
            adr: AdrMode::Fixed(deck_keys::default_usize("peridynamics.adr_iterations")),
            precracks: Vec::new(),
            time_step: None,
            damping: None,
            crack_damage: deck_keys::default_f64("analysis.crack_damage"),
            collapse_factor: deck_keys::default_f64("analysis.collapse_factor"),
            threads: 0,
            linear_substructures: false,
        }
    }
}

impl ModelOptions {
    /// Refuse options that no model can run with, before anything is built: the crack damage
    /// threshold in (0, 1], a collapse factor above 1, at least one ADR iteration and a positive
    /// finite ADR tolerance (docs/design.md §4.2). The damping is checked by [`Model::new`], whose
    /// default depends on the master.
    ///
    /// [`Model::new`]: super::Model::new
    pub(super) fn validate(&self) -> Result<()> {
        let options = self;
        if !(options.crack_damage > 0.0 && options.crack_damage <= 1.0) {
            return Err(Error::InvalidInput(format!(
                "crack_damage must be in (0, 1], got {}",
                options.crack_damage
            )));
        }
        if options.collapse_factor.is_nan() || options.collapse_factor <= 1.0 {
            return Err(Error::InvalidInput(format!(
                "collapse_factor must be > 1, got {}",
                options.collapse_factor
            )));
        }
        match options.adr {
            AdrMode::Fixed(0) => {
                return Err(Error::InvalidInput("adr_iterations must be >= 1".into()))
            }
            AdrMode::Tolerance {
                tol,
                max_iterations,
            } if !(tol > 0.0 && tol.is_finite()) || max_iterations == 0 => {
                return Err(Error::InvalidInput(
                    "adr_tolerance must be > 0 and adr_max_iterations >= 1".into(),
                ))
            }
            _ => {}
        }
        Ok(())
    }
}
