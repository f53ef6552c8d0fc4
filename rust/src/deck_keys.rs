//! Every key of a deck, in one table: its path, type, default, range or allowed values, and a
//! one-line meaning (docs/physics.md §5, docs/design.md §4.2).
//!
//! This table is the single owner of the deck's defaults and ranges. The deck validation in
//! Python (`pdnsm_rs.deck`, through `_core.deck_keys()`) builds its fields from it, the binding's
//! configuration conversion (`rust/src/python/config.rs`) takes its defaults from it, and a test
//! (`tests/test_deck_keys.py`) checks the key tables of `docs/deck.md` against it. Reading it
//! builds nothing: a deck validates without a model.
//!
//! Cross-checks between keys (a horizon not below the spacing, exactly one of `critical_stretch`
//! and `fracture_energy`, ν = 1/3 for the PD methods, ...) are rules of the deck validation, not
//! ranges of one key; the docs write them after the range.

/// The TOML type of a deck key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyType {
    /// A float (an integer is accepted).
    Float,
    /// An integer.
    Int,
    /// `true` / `false`.
    Bool,
    /// A string.
    Str,
    /// A box `[xmin, ymin, xmax, ymax]` (m).
    Box,
    /// A point or vector `[x, y]`.
    Point,
    /// An array of floats (a range applies to each entry).
    Floats,
    /// An array of the directions `"x"`, `"y"`.
    Directions,
}

impl KeyType {
    /// The name used in `_core.deck_keys()` and the docs' type column.
    pub fn name(self) -> &'static str {
        match self {
            KeyType::Float => "float",
            KeyType::Int => "int",
            KeyType::Bool => "bool",
            KeyType::Str => "string",
            KeyType::Box => "box",
            KeyType::Point => "point",
            KeyType::Floats => "floats",
            KeyType::Directions => "directions",
        }
    }
}

/// The default of a deck key.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KeyDefault {
    /// The key must be given.
    Required,
    /// Optional, with no value when absent (e.g. one of two alternatives).
    Unset,
    /// Optional; when absent the value is derived from other quantities, as the text says
    /// (e.g. the horizon, 3 × spacing).
    Derived(&'static str),
    /// A float.
    Float(f64),
    /// An integer.
    Int(i64),
    /// A boolean.
    Bool(bool),
    /// A string.
    Str(&'static str),
    /// An empty array.
    Empty,
}

/// One end of a numeric range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    /// The bound.
    pub value: f64,
    /// Whether the bound itself is allowed.
    pub inclusive: bool,
}

/// One key of a deck.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeckKey {
    /// Dotted path: `section.key` (`support.box` for an array of tables), or `key` at the top.
    pub path: &'static str,
    /// TOML type.
    pub kind: KeyType,
    /// Default.
    pub default: KeyDefault,
    /// Lower end of the range, if any.
    pub min: Option<Limit>,
    /// Upper end of the range, if any.
    pub max: Option<Limit>,
    /// Allowed values of a string key (empty: any); in the order the messages list them.
    pub choices: &'static [&'static str],
    /// What it means, in one line.
    pub meaning: &'static str,
}

const fn gt(value: f64) -> Option<Limit> {
    Some(Limit {
        value,
        inclusive: false,
    })
}
const fn ge(value: f64) -> Option<Limit> {
    Some(Limit {
        value,
        inclusive: true,
    })
}
const fn lt(value: f64) -> Option<Limit> {
    Some(Limit {
        value,
        inclusive: false,
    })
}
const fn le(value: f64) -> Option<Limit> {
    Some(Limit {
        value,
        inclusive: true,
    })
}

/// A key without a range.
const fn key(
    path: &'static str,
    kind: KeyType,
    default: KeyDefault,
    meaning: &'static str,
) -> DeckKey {
    DeckKey {
        path,
        kind,
        default,
        min: None,
        max: None,
        choices: &[],
        meaning,
    }
}

/// A numeric key with a range.
const fn num(
    path: &'static str,
    kind: KeyType,
    default: KeyDefault,
    min: Option<Limit>,
    max: Option<Limit>,
    meaning: &'static str,
) -> DeckKey {
    DeckKey {
        path,
        kind,
        default,
        min,
        max,
        choices: &[],
        meaning,
    }
}

/// A string key with its allowed values.
const fn choice(
    path: &'static str,
    default: &'static str,
    choices: &'static [&'static str],
    meaning: &'static str,
) -> DeckKey {
    DeckKey {
        path,
        kind: KeyType::Str,
        default: KeyDefault::Str(default),
        min: None,
        max: None,
        choices,
        meaning,
    }
}

/// A string key with its allowed values whose default is derived, as the text says.
const fn choice_derived(
    path: &'static str,
    derived: &'static str,
    choices: &'static [&'static str],
    meaning: &'static str,
) -> DeckKey {
    DeckKey {
        path,
        kind: KeyType::Str,
        default: KeyDefault::Derived(derived),
        min: None,
        max: None,
        choices,
        meaning,
    }
}

/// Largest worker-thread count accepted (a thread pool of millions would exhaust the machine).
pub const MAX_THREADS: usize = 1024;
/// Largest ADR iteration count per master step accepted (`adr_iterations`, `adr_max_iterations`).
pub const MAX_ADR_ITERATIONS: usize = 1_000_000;

use KeyDefault::{Bool, Derived, Empty, Float, Int, Required, Str, Unset};
use KeyType as T;

/// Every deck key, section by section in the order of docs/deck.md.
pub static DECK_KEYS: &[DeckKey] = &[
    key("title", T::Str, Str(""), "shown in summaries and plots"),
    // [material] (docs/physics.md §1.2)
    num(
        "material.youngs_modulus",
        T::Float,
        Required,
        gt(0.0),
        None,
        "Young's modulus E (Pa)",
    ),
    num(
        "material.poissons_ratio",
        T::Float,
        Float(1.0 / 3.0),
        gt(-1.0),
        lt(0.5),
        "Poisson's ratio; = 1/3 for the PD methods (docs/physics.md §1.2)",
    ),
    num(
        "material.density",
        T::Float,
        Float(2400.0),
        gt(0.0),
        None,
        "density of the master (kg/m³)",
    ),
    num(
        "material.thickness",
        T::Float,
        Required,
        gt(0.0),
        None,
        "thickness t (m): of the slab in plane stress, of the slice modelled in plane strain",
    ),
    choice(
        "material.plane",
        "stress",
        &["stress", "strain"],
        "the 2-D idealisation: stress (σ_zz = 0, a thin slab) or strain (ε_zz = 0, a long body); strain with method fe only (docs/physics.md §4.2)",
    ),
    // [mesh]
    key(
        "mesh.x",
        T::Floats,
        Unset,
        "grid lines in x (m), strictly increasing",
    ),
    key(
        "mesh.y",
        T::Floats,
        Unset,
        "grid lines in y (m), strictly increasing",
    ),
    key(
        "mesh.file",
        T::Str,
        Unset,
        "a quad mesh file read with meshio, relative to the deck",
    ),
    // [[support]]
    key(
        "support.box",
        T::Box,
        Unset,
        "master nodes in the box are fixed (exactly one of box or group)",
    ),
    key(
        "support.group",
        T::Str,
        Unset,
        "the nodes of a named set of the mesh file are fixed (a Gmsh physical group, an Abaqus set)",
    ),
    key(
        "support.fix",
        T::Directions,
        Required,
        "the fixed directions",
    ),
    // [[load]] (docs/physics.md §5.2)
    key(
        "load.box",
        T::Box,
        Unset,
        "master nodes sharing the total force, or each prescribed the displacement (exactly one of box or group)",
    ),
    key(
        "load.group",
        T::Str,
        Unset,
        "the nodes of a named set of the mesh file share the total force, or are each prescribed the displacement",
    ),
    key(
        "load.direction",
        T::Point,
        Required,
        "direction of the force (normalised)",
    ),
    num(
        "load.increment",
        T::Float,
        Unset,
        gt(0.0),
        None,
        "linear ramp: F at step n = n × increment (N)",
    ),
    num(
        "load.value",
        T::Float,
        Unset,
        gt(0.0),
        None,
        "constant force (N)",
    ),
    num(
        "load.displacement_increment",
        T::Float,
        Unset,
        gt(0.0),
        None,
        "displacement control, a ramp: u at step n = n × this (m) along direction (x or y)",
    ),
    num(
        "load.displacement",
        T::Float,
        Unset,
        gt(0.0),
        None,
        "displacement control, constant (m) along direction (x or y)",
    ),
    key(
        "load.control",
        T::Str,
        Unset,
        "control by an observation: the [[observe]] name whose value follows displacement_increment or displacement; the load is the force that gives it",
    ),
    key(
        "load.plate",
        T::Bool,
        Bool(false),
        "a rigid loading plate: where a node of the box lies in a PD region, the particles within a horizon of it move with the node along direction (docs/physics.md §5.11); nsm only for a force (a prescribed displacement always holds them so)",
    ),
    // [peridynamics] (docs/physics.md §1–3, §5.3, §8.2)
    num(
        "peridynamics.spacing",
        T::Float,
        Required,
        gt(0.0),
        None,
        "particle spacing dx (m)",
    ),
    num(
        "peridynamics.horizon",
        T::Float,
        Derived("3 × spacing"),
        gt(0.0),
        None,
        "horizon δ (m)",
    ),
    choice(
        "peridynamics.kernel",
        "huang",
        &["constant", "conical", "huang"],
        "micromodulus kernel g(ξ, δ) (docs/physics.md §1.3)",
    ),
    num(
        "peridynamics.micromodulus",
        T::Float,
        Derived("from E"),
        gt(0.0),
        None,
        "areal micromodulus c0 (N/m⁵)",
    ),
    num(
        "peridynamics.critical_stretch",
        T::Float,
        Unset,
        gt(0.0),
        None,
        "critical stretch s0",
    ),
    num(
        "peridynamics.fracture_energy",
        T::Float,
        Unset,
        gt(0.0),
        None,
        "fracture energy G0 (N/m)",
    ),
    choice(
        "peridynamics.bond_law",
        "brittle",
        &["brittle", "bilinear", "trilinear"],
        "bond force–stretch law: brittle, or linear (bilinear) or Petersson two-branch \
         (trilinear) softening (docs/physics.md §1.7)",
    ),
    num(
        "peridynamics.tensile_strength",
        T::Float,
        Unset,
        gt(0.0),
        None,
        "tensile strength f_t (Pa) of a softening law: s0 = f_t/E (docs/physics.md §1.7)",
    ),
    choice(
        "peridynamics.tensile_strength_of",
        "bond",
        &["bond", "material"],
        "what tensile_strength is the strength of: a bond (s0 = f_t/E) or the PD material in \
         uniaxial tension (s0 = f_t/(κ E), docs/physics.md §1.7)",
    ),
    choice(
        "peridynamics.surface_correction",
        "energy",
        &["none", "energy"],
        "energy-method surface correction (docs/physics.md §2.2)",
    ),
    choice(
        "peridynamics.surface_reference",
        "bulk",
        &["bulk", "classical"],
        "reference energy w∞ of the correction (docs/physics.md §2.2)",
    ),
    choice(
        "peridynamics.bond_factor",
        "mo14",
        &["mo14", "paper"],
        "combination of the node factors into a bond factor (docs/physics.md §2.3)",
    ),
    choice(
        "peridynamics.volume_correction",
        "mo14",
        &["mo14", "none"],
        "partial-volume factor β (docs/physics.md §2.1)",
    ),
    choice(
        "peridynamics.notch",
        "cut",
        &["cut", "removal_only"],
        "pre-cracks cut bonds and remove particles, or only remove particles",
    ),
    key(
        "peridynamics.boundary_bonds_breakable",
        T::Bool,
        Bool(true),
        "bonds with an embedded or fixed end may break (docs/physics.md §5.3)",
    ),
    choice(
        "peridynamics.solver",
        "equilibrium",
        &["equilibrium", "adr"],
        "how every PD substructure answers a master step: at static equilibrium with its embedded nodes (docs/physics.md §5.7), or with the paper's ADR iterations (§3, §5.5)",
    ),
    num(
        "peridynamics.break_fraction",
        T::Float,
        Float(0.05),
        gt(0.0),
        le(1.0),
        "equilibrium solver: per re-solve only the bonds within this fraction of the largest s/s0 break (docs/physics.md §5.7)",
    ),
    num(
        "peridynamics.adr_iterations",
        T::Int,
        Int(1),
        ge(1.0),
        le(MAX_ADR_ITERATIONS as f64),
        "ADR iterations per master step (docs/physics.md §3)",
    ),
    num(
        "peridynamics.adr_tolerance",
        T::Float,
        Unset,
        gt(0.0),
        lt(1.0),
        "iterate ADR each step to this relative residual (docs/physics.md §5.5)",
    ),
    num(
        "peridynamics.adr_max_iterations",
        T::Int,
        Int(1000),
        ge(1.0),
        le(MAX_ADR_ITERATIONS as f64),
        "cap of the iterative ADR mode",
    ),
    num(
        "peridynamics.adr_mass_factor",
        T::Float,
        Float(5.0),
        gt(0.0),
        None,
        "safety factor of the ADR fictitious density (docs/physics.md §3)",
    ),
    // [[substructure]]
    key(
        "substructure.box",
        T::Box,
        Required,
        "master elements (by centroid) that are PD from the start",
    ),
    // [[precrack]] (docs/physics.md §8.2)
    key(
        "precrack.from",
        T::Point,
        Required,
        "start of the notch segment (m)",
    ),
    key(
        "precrack.to",
        T::Point,
        Required,
        "end of the notch segment (m)",
    ),
    num(
        "precrack.width",
        T::Float,
        Float(0.0),
        ge(0.0),
        None,
        "particles within width/2 of the segment are removed (m)",
    ),
    // [[observe]] (docs/physics.md §5.9)
    key(
        "observe.name",
        T::Str,
        Required,
        "the history.csv column and summary name of the observation",
    ),
    key(
        "observe.from",
        T::Point,
        Required,
        "the observed point (m); a gauge's first point",
    ),
    key(
        "observe.to",
        T::Point,
        Unset,
        "a gauge's second point (m): the change of the distance from `from` (a CMOD, a clip gauge)",
    ),
    key(
        "observe.direction",
        T::Point,
        Unset,
        "the displacement of `from` along this direction (normalised): a deflection",
    ),
    // [crack_detection] (docs/physics.md §5.4 step 5)
    key(
        "crack_detection.enabled",
        T::Bool,
        Bool(false),
        "adaptive NSM: isolate elements at run time",
    ),
    choice_derived(
        "crack_detection.criterion",
        "max_principal_stress with softening bonds, else max_principal_strain",
        &["max_principal_strain", "max_principal_stress"],
        "the master's measure that isolates an element: its max principal strain against s0, or its max principal stress against f_t (docs/physics.md §5.4 step 5)",
    ),
    num(
        "crack_detection.threshold",
        T::Float,
        Float(0.4),
        gt(0.0),
        le(1.0),
        "max_principal_strain: trips at strain ≥ threshold × s0",
    ),
    num(
        "crack_detection.strength_fraction",
        T::Float,
        Float(0.9),
        gt(0.0),
        le(1.0),
        "max_principal_stress: trips at stress ≥ strength_fraction × f_t",
    ),
    num(
        "crack_detection.every",
        T::Int,
        Int(100),
        ge(1.0),
        None,
        "steps between checks of the criterion",
    ),
    key(
        "crack_detection.growth",
        T::Bool,
        Bool(true),
        "absorb the elements proposed for growth",
    ),
    num(
        "crack_detection.buffer",
        T::Int,
        Int(0),
        ge(0.0),
        le(5.0),
        "rings of neighbouring elements isolated together",
    ),
    key(
        "crack_detection.along_support",
        T::Bool,
        Bool(true),
        "an isolated element on a support brings the elements along it",
    ),
    // [analysis] (docs/physics.md §5.2, §5.6)
    choice(
        "analysis.method",
        "nsm",
        &["nsm", "pdfem", "fullpd", "fe"],
        "the analysis method (docs/design.md §2)",
    ),
    choice(
        "analysis.scheme",
        "explicit",
        &["explicit", "quasistatic"],
        "explicit: the master by central differences (docs/physics.md §5.2); quasistatic: equilibrium of the whole model at load levels record_every steps apart (docs/physics.md §5.8)",
    ),
    num(
        "analysis.time_step",
        T::Float,
        Derived("0.9 × critical"),
        gt(0.0),
        None,
        "master time step (s)",
    ),
    num(
        "analysis.damping",
        T::Float,
        Derived("2 ω1"),
        ge(0.0),
        None,
        "mass-proportional damping α (1/s)",
    ),
    num(
        "analysis.max_steps",
        T::Int,
        Int(80000),
        ge(1.0),
        None,
        "largest number of master steps",
    ),
    num(
        "analysis.record_every",
        T::Int,
        Int(500),
        ge(1.0),
        None,
        "steps between records",
    ),
    choice_derived(
        "analysis.levels",
        "self-sized, or fixed when the deck states record_every",
        &["self-sized", "fixed"],
        "quasistatic: self-sized levels, a whole number of steps each, sized by level_tolerance (docs/physics.md §5.8); fixed: record_every steps each",
    ),
    num(
        "analysis.level_tolerance",
        T::Float,
        Float(0.005),
        gt(0.0),
        None,
        "self-sized levels: the largest rise of a softening bond's largest stretch in one level, over s1 − s0",
    ),
    num(
        "analysis.record_interval",
        T::Float,
        Derived("max_steps × the first load's increment / 100"),
        gt(0.0),
        None,
        "self-sized levels: a record at the first level that reaches each multiple of this change of the first load's magnitude (N, or m), and at the peak and the stop",
    ),
    num(
        "analysis.collapse_factor",
        T::Float,
        Float(10.0),
        gt(1.0),
        None,
        "collapse: loaded displacement above this × its linear-elastic value",
    ),
    num(
        "analysis.crack_damage",
        T::Float,
        Float(0.35),
        gt(0.0),
        le(1.0),
        "a particle with damage ≥ this counts as cracked",
    ),
    choice(
        "analysis.stop_at",
        "collapse",
        &["through_crack", "collapse", "load_drop", "max_steps"],
        "when the run stops early",
    ),
    num(
        "analysis.stop_fraction",
        T::Float,
        Float(0.1),
        gt(0.0),
        lt(1.0),
        "load_drop: the reaction after its peak below this × the peak",
    ),
    num(
        "analysis.threads",
        T::Int,
        Derived("all cores"),
        ge(1.0),
        le(MAX_THREADS as f64),
        "worker threads",
    ),
    // [output] (docs/design.md §4.3)
    key(
        "output.directory",
        T::Str,
        Derived("results/<deck stem>"),
        "results directory, relative to the current directory",
    ),
    key("output.vtk", T::Bool, Bool(true), "write the VTU snapshots"),
    key("output.plots", T::Bool, Bool(true), "write the plots"),
    num(
        "output.checkpoint_every",
        T::Int,
        Int(0),
        ge(0.0),
        None,
        "records between checkpoints (0: only on interrupt and at the end)",
    ),
    num(
        "output.snapshot_loads",
        T::Floats,
        Empty,
        gt(0.0),
        None,
        "loads of the damage snapshots (N); empty: chosen automatically",
    ),
];

/// The key at `path`, if the deck has one.
pub fn deck_key(path: &str) -> Option<&'static DeckKey> {
    DECK_KEYS.iter().find(|k| k.path == path)
}

fn known(path: &str) -> &'static DeckKey {
    deck_key(path).unwrap_or_else(|| panic!("no deck key {path:?} in DECK_KEYS"))
}

/// The float default of `path` (for `ModelOptions::default` and the binding's conversion).
///
/// # Panics
/// If `path` is not a key with a float default (a programming error, caught by the tests).
pub fn default_f64(path: &str) -> f64 {
    match known(path).default {
        Float(v) => v,
        d => panic!("deck key {path:?} has no float default ({d:?})"),
    }
}

/// The integer default of `path`, as a count.
///
/// # Panics
/// If `path` is not a key with a non-negative integer default.
pub fn default_usize(path: &str) -> usize {
    match known(path).default {
        Int(v) if v >= 0 => v as usize,
        d => panic!("deck key {path:?} has no count default ({d:?})"),
    }
}

/// The boolean default of `path`.
///
/// # Panics
/// If `path` is not a key with a boolean default.
pub fn default_bool(path: &str) -> bool {
    match known(path).default {
        Bool(v) => v,
        d => panic!("deck key {path:?} has no boolean default ({d:?})"),
    }
}

/// The string default of `path`.
///
/// # Panics
/// If `path` is not a key with a string default.
pub fn default_str(path: &str) -> &'static str {
    match known(path).default {
        Str(v) => v,
        d => panic!("deck key {path:?} has no string default ({d:?})"),
    }
}

/// The allowed values of `path`, as a message lists them: `a, b or c`.
pub fn choices_text(path: &str) -> String {
    let c = known(path).choices;
    match c.split_last() {
        None => String::new(),
        Some((last, [])) => (*last).to_string(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

/// A number as the docs write it: `0.5`, `1`, `1000000`.
fn number_text(v: f64) -> String {
    if v == v.trunc() && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else {
        format!("{v}")
    }
}

impl DeckKey {
    /// The default as docs/deck.md writes it: `required`, `—`, the derivation, or the value
    /// (strings quoted, booleans and arrays as TOML writes them).
    pub fn default_text(&self) -> String {
        match self.default {
            Required => "required".into(),
            Unset => "—".into(),
            Derived(s) => s.into(),
            Float(v) => number_text(v),
            Int(v) => v.to_string(),
            Bool(v) => v.to_string(),
            Str(s) => format!("{s:?}"),
            Empty => "[]".into(),
        }
    }

    /// The range as docs/deck.md writes it: `> 0`, `≥ 1`, `(0, 1]`, `[0, 5]`, `0 only`, the
    /// allowed values in backticks, or empty; an array's range applies to `each` entry.
    pub fn range_text(&self) -> String {
        if !self.choices.is_empty() {
            let c: Vec<String> = self.choices.iter().map(|c| format!("`{c}`")).collect();
            return c.join(", ");
        }
        let s = match (self.min, self.max) {
            (None, None) => return String::new(),
            (Some(a), None) => format!(
                "{} {}",
                if a.inclusive { "≥" } else { ">" },
                number_text(a.value)
            ),
            (None, Some(b)) => format!(
                "{} {}",
                if b.inclusive { "≤" } else { "<" },
                number_text(b.value)
            ),
            (Some(a), Some(b)) if a.inclusive && b.inclusive && a.value == b.value => {
                format!("{} only", number_text(a.value))
            }
            (Some(a), Some(b)) => format!(
                "{}{}, {}{}",
                if a.inclusive { "[" } else { "(" },
                number_text(a.value),
                number_text(b.value),
                if b.inclusive { "]" } else { ")" }
            ),
        };
        if self.kind == KeyType::Floats {
            format!("each {s}")
        } else {
            s
        }
    }

    /// Whether `v` lies in the key's numeric range (true when it has none).
    pub fn in_range(&self, v: f64) -> bool {
        let above = self.min.is_none_or(|a| {
            if a.inclusive {
                v >= a.value
            } else {
                v > a.value
            }
        });
        let below = self.max.is_none_or(|b| {
            if b.inclusive {
                v <= b.value
            } else {
                v < b.value
            }
        });
        above && below
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_unique_and_defaults_typed() {
        for (i, k) in DECK_KEYS.iter().enumerate() {
            assert!(
                DECK_KEYS[..i].iter().all(|o| o.path != k.path),
                "{} twice",
                k.path
            );
            match (k.kind, k.default) {
                (_, Required | Unset | Derived(_)) => {}
                (KeyType::Float, Float(v)) => assert!(k.in_range(v), "{}", k.path),
                (KeyType::Int, Int(v)) => assert!(k.in_range(v as f64), "{}", k.path),
                (KeyType::Bool, Bool(_)) | (KeyType::Floats, Empty) => {}
                (KeyType::Str, Str(s)) => {
                    assert!(k.choices.is_empty() || k.choices.contains(&s), "{}", k.path)
                }
                (kind, d) => panic!("{}: {kind:?} with default {d:?}", k.path),
            }
        }
    }

    #[test]
    fn accessors_and_texts() {
        assert_eq!(default_f64("analysis.crack_damage"), 0.35);
        assert_eq!(default_f64("analysis.collapse_factor"), 10.0);
        assert_eq!(default_usize("peridynamics.adr_max_iterations"), 1000);
        assert!(default_bool("peridynamics.boundary_bonds_breakable"));
        assert_eq!(default_str("peridynamics.kernel"), "huang");
        assert_eq!(
            choices_text("peridynamics.kernel"),
            "constant, conical or huang"
        );
        assert_eq!(choices_text("peridynamics.notch"), "cut or removal_only");
        let k = |p| deck_key(p).unwrap();
        assert_eq!(k("analysis.crack_damage").range_text(), "(0, 1]");
        assert_eq!(k("material.density").range_text(), "> 0");
        assert_eq!(k("output.snapshot_loads").range_text(), "each > 0");
        assert_eq!(k("peridynamics.kernel").default_text(), "\"huang\"");
        assert_eq!(k("peridynamics.adr_mass_factor").default_text(), "5");
        assert!(k("analysis.crack_damage").in_range(1.0));
        assert!(!k("analysis.crack_damage").in_range(0.0));
    }
}
