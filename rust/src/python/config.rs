//! The configuration dict of `_core.Model` (built by `pdnsm_rs.build.model_config`) converted
//! into the core's inputs: the master's material, supports and loads, the [`ModelOptions`] and
//! the [`PdParams`] (docs/design.md §4.2).
//!
//! Only conversion lives here: every default of an absent key comes from the deck table
//! ([`crate::deck_keys`]), every rule on the values is the core's (checked when the model is
//! built), apart from the caps on threads and ADR iterations, which are also the table's.

use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::errors::{to_pyerr, DeckError};
use crate::coupling::{
    AdrMode, Analysis, Method, ModelOptions, Observation, Scheme, Solver, StopAt,
};
use crate::deck_keys::{
    choices_text, default_bool, default_f64, default_str, default_usize, MAX_ADR_ITERATIONS,
    MAX_THREADS,
};
use crate::fe::master::{Control, LeadControl, LeadLoad, LoadKind, NodalLoad};
use crate::fe::q4::{Elastic2d, Plane};
use crate::pd::{
    BondFactor, BondLaw, BondLawKind, Kernel, NotchMode, PdParams, Precrack, StrengthOf,
    SurfaceCorrection, SurfaceReference, VolumeCorrection,
};

/// `threads` absent from the configuration: the core's "one per available core" (a
/// [`crate::par::Team`] of 0 threads), which is what the deck's default "all cores" means.
const THREADS_ALL_CORES: usize = 0;

fn missing(key: &str) -> PyErr {
    DeckError::new_err(format!("model configuration: missing key {key:?}"))
}

fn key_err(key: &str, e: impl Into<PyErr>) -> PyErr {
    let e: PyErr = e.into();
    DeckError::new_err(format!("model configuration: key {key:?}: {e}"))
}

/// A required key of the configuration (DeckError naming it when missing or of the wrong type).
pub(crate) fn req<'py, T: for<'a> FromPyObject<'a, 'py>>(
    d: &Bound<'py, PyDict>,
    key: &str,
) -> PyResult<T> {
    match d.get_item(key)? {
        Some(v) if !v.is_none() => v.extract::<T>().map_err(|e| key_err(key, e)),
        _ => Err(missing(key)),
    }
}

/// An optional key (absent or None: `None`).
pub(crate) fn opt<'py, T: for<'a> FromPyObject<'a, 'py>>(
    d: &Bound<'py, PyDict>,
    key: &str,
) -> PyResult<Option<T>> {
    match d.get_item(key)? {
        Some(v) if !v.is_none() => v.extract::<T>().map(Some).map_err(|e| key_err(key, e)),
        _ => Ok(None),
    }
}

/// A value outside the allowed ones of deck key `path`.
pub(crate) fn bad(path: &str, value: &str, expected: &str) -> PyErr {
    DeckError::new_err(format!(
        "model configuration: {path} = {value:?}: expected {expected}"
    ))
}

/// A string deck key that names one of a core enum's variants.
pub(crate) trait DeckChoice: Sized {
    /// The deck key (its allowed values and default are in [`crate::deck_keys::DECK_KEYS`]).
    const PATH: &'static str;
    /// The variant named `name`, if any.
    fn from_name(name: &str) -> Option<Self>;

    /// The variant named `name`, or the DeckError listing the allowed values.
    fn from_deck(name: &str) -> PyResult<Self> {
        Self::from_name(name).ok_or_else(|| bad(Self::PATH, name, &choices_text(Self::PATH)))
    }
}

impl DeckChoice for Kernel {
    const PATH: &'static str = "peridynamics.kernel";
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "constant" => Some(Kernel::Constant),
            "conical" => Some(Kernel::Conical),
            "huang" => Some(Kernel::Huang),
            _ => None,
        }
    }
}

impl DeckChoice for BondLawKind {
    const PATH: &'static str = "peridynamics.bond_law";
    fn from_name(name: &str) -> Option<Self> {
        BondLawKind::ALL.into_iter().find(|k| k.name() == name)
    }
}

impl DeckChoice for StrengthOf {
    const PATH: &'static str = "peridynamics.tensile_strength_of";
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "bond" => Some(StrengthOf::Bond),
            "material" => Some(StrengthOf::Material),
            _ => None,
        }
    }
}

impl DeckChoice for VolumeCorrection {
    const PATH: &'static str = "peridynamics.volume_correction";
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "mo14" => Some(VolumeCorrection::Mo14Linear),
            "none" => Some(VolumeCorrection::None),
            _ => None,
        }
    }
}

impl DeckChoice for SurfaceReference {
    const PATH: &'static str = "peridynamics.surface_reference";
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "bulk" => Some(SurfaceReference::BulkPd),
            "classical" => Some(SurfaceReference::Classical),
            _ => None,
        }
    }
}

impl DeckChoice for BondFactor {
    const PATH: &'static str = "peridynamics.bond_factor";
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "mo14" => Some(BondFactor::Mo14),
            "paper" => Some(BondFactor::PaperLiteral),
            _ => None,
        }
    }
}

/// Whether the energy correction is on (`peridynamics.surface_correction`); its reference and
/// combination are separate keys.
#[derive(Clone, Copy)]
enum SurfaceCorrectionKind {
    None,
    Energy,
}

impl DeckChoice for SurfaceCorrectionKind {
    const PATH: &'static str = "peridynamics.surface_correction";
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "none" => Some(SurfaceCorrectionKind::None),
            "energy" => Some(SurfaceCorrectionKind::Energy),
            _ => None,
        }
    }
}

impl DeckChoice for NotchMode {
    const PATH: &'static str = "peridynamics.notch";
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "cut" => Some(NotchMode::Cut),
            "removal_only" => Some(NotchMode::RemovalOnly),
            _ => None,
        }
    }
}

impl DeckChoice for Solver {
    const PATH: &'static str = "peridynamics.solver";
    fn from_name(name: &str) -> Option<Self> {
        Solver::parse(name).ok()
    }
}

impl DeckChoice for Plane {
    const PATH: &'static str = "material.plane";
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "stress" => Some(Plane::Stress),
            "strain" => Some(Plane::Strain),
            _ => None,
        }
    }
}

impl DeckChoice for Scheme {
    const PATH: &'static str = "analysis.scheme";
    fn from_name(name: &str) -> Option<Self> {
        Scheme::parse(name).ok()
    }
}

impl DeckChoice for StopAt {
    const PATH: &'static str = "analysis.stop_at";
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "through_crack" => Some(StopAt::ThroughCrack),
            "collapse" => Some(StopAt::Collapse),
            "load_drop" => Some(StopAt::LoadDrop),
            "max_steps" => Some(StopAt::MaxSteps),
            _ => None,
        }
    }
}

/// The deck key `T::PATH` stored under `key` in `d`: parsed when given, the table's default
/// when absent.
fn choice<T: DeckChoice>(d: &Bound<'_, PyDict>, key: &str) -> PyResult<T> {
    match opt::<String>(d, key)? {
        Some(name) => T::from_deck(&name),
        None => T::from_deck(default_str(T::PATH)),
    }
}

/// The last segment of a deck path (`peridynamics.adr_mass_factor` -> `adr_mass_factor`): the
/// configuration's key of that deck key.
fn leaf(path: &str) -> &str {
    path.rsplit('.').next().unwrap_or(path)
}

/// A float deck key stored under its last segment, the table's default when absent.
fn f64_or_default(d: &Bound<'_, PyDict>, path: &str) -> PyResult<f64> {
    Ok(opt(d, leaf(path))?.unwrap_or_else(|| default_f64(path)))
}

/// A count deck key stored under its last segment, the table's default when absent.
fn usize_or_default(d: &Bound<'_, PyDict>, path: &str) -> PyResult<usize> {
    Ok(opt(d, leaf(path))?.unwrap_or_else(|| default_usize(path)))
}

/// A boolean deck key stored under its last segment, the table's default when absent.
fn bool_or_default(d: &Bound<'_, PyDict>, path: &str) -> PyResult<bool> {
    Ok(opt(d, leaf(path))?.unwrap_or_else(|| default_bool(path)))
}

/// The bond law with its failure parameters (docs/physics.md §1.4, §1.7) for `method`: the keys
/// each law takes, and the refusal naming the key, are [`BondLaw::from_keys`]'s (a softening law
/// has no critical stretch).
fn bond_law(d: &Bound<'_, PyDict>, method: &str) -> PyResult<BondLaw> {
    BondLaw::from_keys(
        choice(d, "bond_law")?,
        opt(d, "critical_stretch")?,
        opt(d, "fracture_energy")?,
        opt(d, "tensile_strength")?,
        method,
    )
    .map_err(|(key, why)| DeckError::new_err(format!("{key}: {why}")))
}

/// The `pd` dict of the configuration as [`PdParams`] (E, ν and t from the material) for the
/// PD method `method`.
pub(crate) fn pd_params(
    d: &Bound<'_, PyDict>,
    mat: &Elastic2d,
    method: Method,
) -> PyResult<PdParams> {
    if let Some(why) = crate::coupling::plane_refusal(method, mat.plane) {
        return Err(DeckError::new_err(format!(
            "model configuration: material.plane: {why}"
        )));
    }
    let kernel: Kernel = choice(d, "kernel")?;
    let bond_law = bond_law(d, method.name())?;
    let volume_correction: VolumeCorrection = choice(d, "volume_correction")?;
    let reference: SurfaceReference = choice(d, "surface_reference")?;
    let combination: BondFactor = choice(d, "bond_factor")?;
    let surface_correction = match choice(d, "surface_correction")? {
        SurfaceCorrectionKind::Energy => SurfaceCorrection::Energy {
            reference,
            combination,
        },
        SurfaceCorrectionKind::None => SurfaceCorrection::None,
    };
    let notch: NotchMode = choice(d, "notch")?;
    Ok(PdParams {
        youngs_modulus: mat.youngs_modulus,
        poissons_ratio: mat.poissons_ratio,
        thickness: mat.thickness,
        spacing: req(d, "spacing")?,
        horizon: req(d, "horizon")?,
        kernel,
        micromodulus: opt(d, "micromodulus")?,
        bond_law,
        tensile_strength_of: choice(d, "tensile_strength_of")?,
        volume_correction,
        surface_correction,
        notch,
        boundary_bonds_breakable: bool_or_default(d, "peridynamics.boundary_bonds_breakable")?,
        adr_mass_factor: f64_or_default(d, "peridynamics.adr_mass_factor")?,
    })
}

/// ADR per master step: to a tolerance (with its cap) or a fixed count (docs/physics.md §3, §5.5).
fn adr_mode(config: &Bound<'_, PyDict>) -> PyResult<AdrMode> {
    Ok(match opt::<f64>(config, "adr_tolerance")? {
        Some(tol) => AdrMode::Tolerance {
            tol,
            max_iterations: usize_or_default(config, "peridynamics.adr_max_iterations")?,
        },
        None => AdrMode::Fixed(usize_or_default(config, "peridynamics.adr_iterations")?),
    })
}

/// The observation that controls the first load, its `control = {from, to | direction}`
/// (docs/physics.md §5.10); None when absent.
fn observation(load: &Bound<'_, PyDict>) -> PyResult<Option<Observation>> {
    let Some(o) = opt::<Bound<'_, PyDict>>(load, "control")? else {
        return Ok(None);
    };
    let from: (f64, f64) = req(&o, "from")?;
    let to: Option<(f64, f64)> = opt(&o, "to")?;
    let direction: Option<(f64, f64)> = opt(&o, "direction")?;
    Ok(Some(match (to, direction) {
        (Some(t), None) => Observation::Gauge {
            from: [from.0, from.1],
            to: [t.0, t.1],
        },
        (None, Some(d)) => Observation::Deflection {
            at: [from.0, from.1],
            direction: [d.0, d.1],
        },
        _ => {
            return Err(DeckError::new_err(
                "load.control: the observation gives exactly one of to and direction",
            ))
        }
    }))
}

/// The first entry of `loads`, the lead load: [`nodal_load`] and, with `control` (the
/// observation that controls it, docs/physics.md §5.10), a ramp of the observation in m, given as
/// displacement_increment or displacement.
fn lead_load(l: &Bound<'_, PyDict>) -> PyResult<LeadLoad> {
    let load = nodal_load(l, 0)?;
    let control = match (observation(l)?, load.control) {
        (None, c) => LeadControl::from(c),
        (Some(obs), Control::Displacement) => LeadControl::Observation(obs),
        (Some(_), Control::Force) => {
            return Err(DeckError::new_err(
                "load.control: the ramp of the observation is displacement_increment or \
                 displacement (m), not a force",
            ))
        }
    };
    Ok(LeadLoad {
        nodes: load.nodes,
        direction: load.direction,
        kind: load.kind,
        control,
        plate: load.plate,
    })
}

/// Entry `k` of `loads`: nodes, unit direction, and exactly one of increment and value (a
/// force) or of displacement_increment and displacement (a prescribed displacement). A
/// `control` is the first entry's alone ([`lead_load`]): the core has no other load that an
/// observation can control.
fn nodal_load(l: &Bound<'_, PyDict>, k: usize) -> PyResult<NodalLoad> {
    if k > 0 && opt::<Bound<'_, PyAny>>(l, "control")?.is_some() {
        return Err(DeckError::new_err(format!(
            "model configuration: loads[{k}].control: only the first load can be controlled by \
             an observation"
        )));
    }
    let nodes: Vec<usize> = req(l, "nodes")?;
    let direction: (f64, f64) = req(l, "direction")?;
    let plate = opt::<bool>(l, "plate")?.unwrap_or(false);
    let given = [
        opt::<f64>(l, "increment")?,
        opt::<f64>(l, "value")?,
        opt::<f64>(l, "displacement_increment")?,
        opt::<f64>(l, "displacement")?,
    ];
    let (kind, control) = match given {
        [Some(i), None, None, None] => (LoadKind::Ramp { increment: i }, Control::Force),
        [None, Some(v), None, None] => (LoadKind::Constant(v), Control::Force),
        [None, None, Some(i), None] => (LoadKind::Ramp { increment: i }, Control::Displacement),
        [None, None, None, Some(v)] => (LoadKind::Constant(v), Control::Displacement),
        _ => return Err(DeckError::new_err(
            "load: give exactly one of increment, value, displacement_increment and displacement",
        )),
    };
    Ok(NodalLoad {
        nodes,
        direction: [direction.0, direction.1],
        kind,
        control,
        plate,
    })
}

/// Everything `_core.Model(nodes, elements, config)` needs besides the mesh arrays.
pub(crate) struct ModelConfig {
    /// Material of the master (plane stress or plane strain).
    pub material: Elastic2d,
    /// Density of the master (kg/m³).
    pub density: f64,
    /// Supported (node, direction) pairs.
    pub supports: Vec<(usize, usize)>,
    /// The lead load (the first), if any.
    pub lead: Option<LeadLoad>,
    /// The other nodal loads, in deck order.
    pub loads: Vec<NodalLoad>,
    /// The model's options.
    pub options: ModelOptions,
    /// Element sets of the up-front substructures.
    pub substructures: Vec<Vec<usize>>,
    /// TEST-ONLY (issue 7): impose `forced_time_step` without the stability check.
    pub forced_time_step: Option<f64>,
}

impl ModelConfig {
    /// Convert the configuration dict (DeckError naming the key on any problem).
    pub(crate) fn from_dict(config: &Bound<'_, PyDict>) -> PyResult<ModelConfig> {
        let mat_d: Bound<'_, PyDict> = req(config, "material")?;
        let material = Elastic2d {
            youngs_modulus: req(&mat_d, "youngs_modulus")?,
            poissons_ratio: req(&mat_d, "poissons_ratio")?,
            thickness: req(&mat_d, "thickness")?,
            plane: choice(&mat_d, "plane")?,
        };
        let density: f64 = req(&mat_d, "density")?;
        let method = Method::parse(&req::<String>(config, "method")?).map_err(to_pyerr)?;
        let supports: Vec<(usize, usize)> = opt(config, "supports")?.unwrap_or_default();
        let loads: Vec<Bound<'_, PyDict>> = opt(config, "loads")?.unwrap_or_default();
        let pd = match opt::<Bound<'_, PyDict>>(config, "pd")? {
            Some(d) if method != Method::Fe => Some(pd_params(&d, &material, method)?),
            _ => None,
        };
        let precracks: Vec<(f64, f64, f64, f64, f64)> =
            opt(config, "precracks")?.unwrap_or_default();
        let substructures: Vec<Vec<usize>> = opt(config, "substructures")?.unwrap_or_default();
        let adr = adr_mode(config)?;
        // TEST-ONLY escape hatch (issue 7): `unsafe_time_step = True` imposes `time_step` without
        // the stability check, so that the instability guards can be exercised.
        let unsafe_dt: bool = opt(config, "unsafe_time_step")?.unwrap_or(false);
        let time_step: Option<f64> = opt(config, "time_step")?;
        if unsafe_dt && time_step.is_none() {
            return Err(DeckError::new_err(
                "model configuration: unsafe_time_step needs a time_step",
            ));
        }
        let threads: usize = opt(config, "threads")?.unwrap_or(THREADS_ALL_CORES);
        if threads > MAX_THREADS {
            return Err(DeckError::new_err(format!(
                "analysis.threads = {threads}: at most {MAX_THREADS} worker threads"
            )));
        }
        let adr_n = match adr {
            AdrMode::Fixed(k) => k,
            AdrMode::Tolerance { max_iterations, .. } => max_iterations,
        };
        if adr_n > MAX_ADR_ITERATIONS {
            return Err(DeckError::new_err(format!(
                "peridynamics: {adr_n} ADR iterations per step is above the limit of {MAX_ADR_ITERATIONS}"
            )));
        }
        let analysis = Analysis::new(method, choice(config, "scheme")?, choice(config, "solver")?)
            .map_err(to_pyerr)?;
        let options = ModelOptions {
            analysis,
            pd,
            break_fraction: f64_or_default(config, "peridynamics.break_fraction")?,
            level_steps: opt::<u64>(config, "record_every")?
                .unwrap_or_else(|| default_usize("analysis.record_every") as u64),
            // Self-sized levels: the deck's `analysis.levels` resolved by pdnsm_rs.build.
            level_tolerance: opt(config, "level_tolerance")?,
            adr,
            precracks: precracks
                .iter()
                .map(|&(x0, y0, x1, y1, w)| Precrack {
                    from: [x0, y0],
                    to: [x1, y1],
                    width: w,
                })
                .collect(),
            time_step: if unsafe_dt { None } else { time_step },
            damping: opt(config, "damping")?,
            crack_damage: f64_or_default(config, "analysis.crack_damage")?,
            collapse_factor: f64_or_default(config, "analysis.collapse_factor")?,
            stop_fraction: f64_or_default(config, "analysis.stop_fraction")?,
            threads,
            linear_substructures: false,
            pause_at_collar: opt::<bool>(config, "pause_at_collar")?.unwrap_or(false),
        };
        let lead = loads.first().map(lead_load).transpose()?;
        let mut load_list = Vec::new();
        for (k, l) in loads.iter().enumerate().skip(1) {
            load_list.push(nodal_load(l, k)?);
        }
        Ok(ModelConfig {
            material,
            density,
            supports,
            lead,
            loads: load_list,
            options,
            substructures,
            forced_time_step: if unsafe_dt { time_step } else { None },
        })
    }
}
