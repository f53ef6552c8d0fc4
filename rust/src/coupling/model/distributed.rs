//! Substructures distributed over processes (issue 15, docs/design.md "MPI", docs/decisions.md
//! "MPI"): SPMD with a replicated master.
//!
//! Every process (an MPI rank) builds the same model from the same deck and runs the same run
//! loop and master integration; each one steps only the substructures it *owns*
//! ([`assign_owners`], a deterministic cost-balanced assignment, recomputed when the set of
//! substructures changes). After each master step's substructure phase the owners' answers (the
//! corrector F~_s on the substructure's master nodes, the bonds broken, an error, the non-finite
//! guard) are exchanged in one all-gather ([`Model::exchange_step`]); the master then sums the
//! correctors in substructure order exactly as in one process, so the results are bitwise those of
//! one process for any number of ranks. The event tests that read substructures (elastic limit,
//! through-crack) are answered by the owners and combined (a logical or).
//!
//! At the end of every [`Model::advance`] / [`Model::step`] the owners' PD states (and the
//! equilibrium solver's update logs) are gathered to every rank ([`Model::gather_substructures`]),
//! so that everything read between two advances (records, the crack-detection policy, adaptive
//! isolation and merging, checkpoints) sees the whole model on every rank. The region (factor) of
//! an equilibrium substructure a rank does not own goes stale; it is rebuilt from the gathered body
//! and log (as a restart does, [`crate::pd::equilibrium`]) only if the rank comes to own it.
//!
//! The transport is the [`Collective`] trait: `crate::mpi` implements it over MPI (feature `mpi`);
//! without a communicator (the default) the model is one process and nothing here runs.

use std::sync::Arc;

use super::Model;
use crate::coupling::substructure::Substructure;
use crate::pd::{PdState, RegionLog};
use crate::{Error, Result};

/// The collective operations the distributed model needs (implemented over MPI by `crate::mpi`).
pub trait Collective: Send + Sync {
    /// This process's rank, 0..size.
    fn rank(&self) -> usize;
    /// Number of processes.
    fn size(&self) -> usize;
    /// Every rank's `mine`, in rank order, on every rank (an all-gather of byte buffers).
    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>>;
    /// [`Collective::all_gather`] when every rank knows every rank's size (`sizes`, in rank
    /// order): a transport can then skip the exchange of the sizes (one collective, not two).
    fn all_gather_sized(&self, mine: &[u8], sizes: &[usize]) -> Vec<Vec<u8>> {
        debug_assert_eq!(sizes.get(self.rank()), Some(&mine.len()));
        self.all_gather(mine)
    }
}

/// Messages and bytes sent by this rank (its contributions to the all-gathers).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExchangeStats {
    /// All-gathers in the master steps (one per step with substructures).
    pub step_exchanges: u64,
    /// Bytes this rank contributed to them.
    pub step_bytes: u64,
    /// All-gathers of the event tests (elastic limit, through-crack).
    pub event_exchanges: u64,
    /// All-gathers of the substructure states (end of each advance).
    pub state_exchanges: u64,
    /// Bytes this rank contributed to them.
    pub state_bytes: u64,
}

/// Who steps which substructure, and what a rank keeps of the ones it does not own.
pub(super) struct Distribution {
    comm: Option<Arc<dyn Collective>>,
    /// Owner rank of each substructure (model order); empty until assigned.
    owner: Vec<usize>,
    /// The element lists the assignment was made for.
    keys: Vec<Vec<usize>>,
    /// Equilibrium substructures this rank does not own: their element list and the update log
    /// gathered from the owner (the checkpoint's `equilibrium_log`; the region is stale).
    stale: Vec<(Vec<usize>, RegionLog)>,
    /// Per substructure, the first non-finite particle its owner found in the last guarded step.
    nonfinite: Vec<Option<usize>>,
    stats: ExchangeStats,
}

impl Distribution {
    /// One process: every substructure is this rank's.
    pub(super) fn single() -> Distribution {
        Distribution {
            comm: None,
            owner: Vec::new(),
            keys: Vec::new(),
            stale: Vec::new(),
            nonfinite: Vec::new(),
            stats: ExchangeStats::default(),
        }
    }

    /// Whether the substructures are spread over more than one rank.
    pub(super) fn active(&self) -> bool {
        self.comm.as_ref().is_some_and(|c| c.size() > 1)
    }

    fn rank(&self) -> usize {
        self.comm.as_ref().map_or(0, |c| c.rank())
    }

    /// Whether this rank steps substructure `k`.
    pub(super) fn owns(&self, k: usize) -> bool {
        !self.active() || self.owner.get(k).is_none_or(|&r| r == self.rank())
    }

    /// The update log gathered for the stale substructure over `elements`, if it is one.
    pub(super) fn stale_log(&self, elements: &[usize]) -> Option<&RegionLog> {
        self.stale
            .iter()
            .find(|(e, _)| e.as_slice() == elements)
            .map(|(_, l)| l)
    }

    /// After a restore every rank holds every substructure whole: nothing is stale, and the
    /// assignment is made again at the next advance.
    pub(super) fn forget(&mut self) {
        self.stale.clear();
        self.keys.clear();
        self.owner.clear();
    }
}

/// The cost of stepping a substructure, for the assignment: its bonds (the bond-force pass and the
/// equilibrium solver's work both grow with them), plus its particles.
fn cost(s: &Substructure) -> u64 {
    (s.body().n_bonds() + s.body().n_particles()) as u64
}

/// Deterministic cost-balanced assignment of substructures to `ranks` (the longest-processing-time
/// rule): substructures by decreasing cost (ties: model order) each go to the rank with the least
/// cost so far (ties: the lower rank). Returns the owner of each substructure.
pub fn assign_owners(costs: &[u64], ranks: usize) -> Vec<usize> {
    let ranks = ranks.max(1);
    let mut order: Vec<usize> = (0..costs.len()).collect();
    order.sort_by(|&a, &b| costs[b].cmp(&costs[a]).then(a.cmp(&b)));
    let mut load = vec![0u64; ranks];
    let mut owner = vec![0usize; costs.len()];
    for k in order {
        let r = (0..ranks)
            .min_by(|&a, &b| load[a].cmp(&load[b]).then(a.cmp(&b)))
            .expect("ranks >= 1");
        owner[k] = r;
        load[r] += costs[k];
    }
    owner
}

/// A little-endian byte writer for the exchanges.
#[derive(Default)]
struct Out(Vec<u8>);

impl Out {
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        for &x in v {
            self.f64(x);
        }
    }
    fn vec2s(&mut self, v: &[[f64; 2]]) {
        self.u64(v.len() as u64);
        for x in v {
            self.f64(x[0]);
            self.f64(x[1]);
        }
    }
    fn pairs(&mut self, v: &[[usize; 2]]) {
        self.u64(v.len() as u64);
        for p in v {
            self.u64(p[0] as u64);
            self.u64(p[1] as u64);
        }
    }
    /// A region's restart log ([`RegionLog`]): its breaks, then its secant terms.
    fn region_log(&mut self, log: &RegionLog) {
        self.pairs(&log.broken);
        self.pairs(&log.secant);
        for &k in &log.secant_k {
            self.f64(k);
        }
        self.u64(log.secant_batches.len() as u64);
        for &b in &log.secant_batches {
            self.u64(b as u64);
        }
    }
    fn str(&mut self, s: &str) {
        self.u64(s.len() as u64);
        self.0.extend_from_slice(s.as_bytes());
    }
    fn error(&mut self, e: Option<&Error>) {
        match e {
            None => self.u64(0),
            Some(Error::InvalidInput(m)) => {
                self.u64(1);
                self.str(m)
            }
            Some(Error::Mesh(m)) => {
                self.u64(2);
                self.str(m)
            }
            Some(Error::TimeStep {
                given,
                critical,
                what,
            }) => {
                self.u64(3);
                self.f64(*given);
                self.f64(*critical);
                self.str(what)
            }
            Some(Error::Unsupported(m)) => {
                self.u64(4);
                self.str(m)
            }
            Some(Error::Instability { step, message }) => {
                self.u64(5);
                self.u64(*step);
                self.str(message)
            }
            Some(Error::Interrupted) => self.u64(6),
            Some(Error::Mechanism { step, message }) => {
                self.u64(7);
                self.u64(*step);
                self.str(message)
            }
            Some(Error::NoSymmetricLinearisation(m)) => {
                self.u64(8);
                self.str(m)
            }
        }
    }
}

/// The reader of [`Out`]'s bytes (from ranks running the same code: a short buffer is a bug).
struct In<'a>(&'a [u8]);

impl In<'_> {
    fn u64(&mut self) -> u64 {
        let (h, t) = self.0.split_at(8);
        self.0 = t;
        u64::from_le_bytes(h.try_into().expect("8 bytes"))
    }
    fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }
    fn f64s_into(&mut self, out: &mut Vec<f64>) {
        let n = self.u64() as usize;
        out.clear();
        out.extend((0..n).map(|_| self.f64()));
    }
    fn vec2s(&mut self) -> Vec<[f64; 2]> {
        let n = self.u64() as usize;
        (0..n).map(|_| [self.f64(), self.f64()]).collect()
    }
    fn pairs(&mut self) -> Vec<[usize; 2]> {
        let n = self.u64() as usize;
        (0..n)
            .map(|_| [self.u64() as usize, self.u64() as usize])
            .collect()
    }
    fn region_log(&mut self) -> RegionLog {
        let broken = self.pairs();
        let secant = self.pairs();
        let secant_k = (0..secant.len()).map(|_| self.f64()).collect();
        let n = self.u64() as usize;
        let secant_batches = (0..n).map(|_| self.u64() as usize).collect();
        RegionLog {
            broken,
            secant,
            secant_k,
            secant_batches,
        }
    }
    fn str(&mut self) -> String {
        let n = self.u64() as usize;
        let (h, t) = self.0.split_at(n);
        self.0 = t;
        String::from_utf8_lossy(h).into_owned()
    }
    fn error(&mut self) -> Option<Error> {
        Some(match self.u64() {
            0 => return None,
            1 => Error::InvalidInput(self.str()),
            2 => Error::Mesh(self.str()),
            3 => {
                let given = self.f64();
                let critical = self.f64();
                Error::TimeStep {
                    given,
                    critical,
                    what: self.str(),
                }
            }
            4 => Error::Unsupported(self.str()),
            5 => {
                let step = self.u64();
                Error::Instability {
                    step,
                    message: self.str(),
                }
            }
            7 => {
                let step = self.u64();
                Error::Mechanism {
                    step,
                    message: self.str(),
                }
            }
            8 => Error::NoSymmetricLinearisation(self.str()),
            _ => Error::Interrupted,
        })
    }
}

impl Model {
    /// Spread this model's substructures over the ranks of `comm` (every rank calls this on the
    /// model it built from the same deck). The quasi-static scheme and full PD stay replicated:
    /// every rank computes everything (their steps are whole-model solves).
    pub fn distribute(&mut self, comm: Arc<dyn Collective>) {
        if self.is_quasistatic() || self.options.analysis.method() == super::Method::FullPd {
            return;
        }
        self.dist = Distribution::single();
        self.dist.comm = Some(comm);
    }

    /// (rank, ranks) of the distribution; (0, 1) for one process.
    pub fn ranks(&self) -> (usize, usize) {
        self.dist
            .comm
            .as_ref()
            .map_or((0, 1), |c| (c.rank(), c.size()))
    }

    /// Owner rank of each substructure under the current assignment (all 0 in one process).
    pub fn substructure_owners(&self) -> Vec<usize> {
        (0..self.subs.len())
            .map(|k| {
                if self.dist.active() {
                    self.dist.owner.get(k).copied().unwrap_or(0)
                } else {
                    0
                }
            })
            .collect()
    }

    /// Messages and bytes this rank sent so far.
    pub fn exchange_stats(&self) -> ExchangeStats {
        self.dist.stats
    }

    /// Assign the substructures to the ranks again if they changed since the last assignment
    /// (adaptive NSM created, grew or merged some, or a restore): a substructure a rank comes to
    /// own whose region is stale gets it rebuilt from its body and gathered update log.
    pub(super) fn refresh_owners(&mut self) -> Result<()> {
        if !self.dist.active() {
            return Ok(());
        }
        let same = self.dist.keys.len() == self.subs.len()
            && self
                .dist
                .keys
                .iter()
                .zip(&self.subs)
                .all(|(k, s)| k.as_slice() == s.elements());
        if same {
            return Ok(());
        }
        let size = self.dist.comm.as_ref().map_or(1, |c| c.size());
        let costs: Vec<u64> = self.subs.iter().map(cost).collect();
        self.dist.owner = assign_owners(&costs, size);
        self.dist.keys = self.subs.iter().map(|s| s.elements().to_vec()).collect();
        self.dist.nonfinite = vec![None; self.subs.len()];
        let rank = self.dist.rank();
        for k in 0..self.subs.len() {
            if self.dist.owner[k] != rank {
                continue;
            }
            let Some(pos) = self
                .dist
                .stale
                .iter()
                .position(|(e, _)| e.as_slice() == self.subs[k].elements())
            else {
                continue;
            };
            let (_, log) = self.dist.stale.swap_remove(pos);
            let mut sub = self.subs.remove(k);
            sub.drop_region();
            let r = self.equip(&mut sub, Some(&log));
            self.subs.insert(k, sub);
            r?;
        }
        // Forget the logs of substructures that are gone.
        let keys = &self.dist.keys;
        self.dist.stale.retain(|(e, _)| keys.contains(e));
        Ok(())
    }

    /// After the substructure phase of master step `n`: every owner's answers to every rank (the
    /// corrector on the master nodes, the bonds broken, an error, and at the guarded steps the
    /// first non-finite particle), written into the substructures this rank does not own, so that
    /// the assembly in substructure order is the one-process one.
    pub(super) fn exchange_step(&mut self, n: u64) {
        if !self.dist.active() {
            return;
        }
        let guarded = n % 64 == 0;
        let comm = Arc::clone(self.dist.comm.as_ref().expect("active"));
        // Every rank's packet size is known to all (its substructures' node counts): one
        // collective. An error travels as a flag here and its message in a second round, taken
        // only when a flag is set (all ranks see the flags).
        let per_sub = |s: &Substructure| {
            let loads = if s.load_u.is_empty() {
                0
            } else {
                s.load_u.len() + 1
            };
            8 * (4 + s.force.len() + loads) + if guarded { 8 } else { 0 }
        };
        let mut sizes = vec![0usize; comm.size()];
        for (k, s) in self.subs.iter().enumerate() {
            sizes[self.dist.owner.get(k).copied().unwrap_or(0)] += per_sub(s);
        }
        let mut out = Out::default();
        let mut failed = false;
        for (k, s) in self.subs.iter().enumerate() {
            if !self.dist.owns(k) {
                continue;
            }
            out.u64(k as u64);
            out.u64(s.newly_broken as u64);
            out.f64s(&s.force);
            if !s.load_u.is_empty() {
                // The particle loads' displacements and work (docs/physics.md §5.11).
                for &v in s.load_u.iter().chain([&s.load_work]) {
                    out.f64(v);
                }
            }
            out.u64(u64::from(s.failure.is_some()));
            failed |= s.failure.is_some();
            if guarded {
                let p = first_nonfinite(s);
                out.u64(p.map_or(u64::MAX, |p| p as u64));
            }
        }
        let all = comm.all_gather_sized(&out.0, &sizes);
        self.dist.stats.step_exchanges += 1;
        self.dist.stats.step_bytes += out.0.len() as u64;
        let mut any_failure = failed;
        for (r, buf) in all.iter().enumerate() {
            if r == comm.rank() {
                continue;
            }
            let mut inp = In(buf);
            while !inp.0.is_empty() {
                let k = inp.u64() as usize;
                let s = &mut self.subs[k];
                s.newly_broken = inp.u64() as usize;
                inp.f64s_into(&mut s.force);
                if !s.load_u.is_empty() {
                    for k in 0..s.load_u.len() {
                        s.load_u[k] = inp.f64();
                    }
                    s.load_work = inp.f64();
                }
                any_failure |= inp.u64() != 0;
                if guarded {
                    let p = inp.u64();
                    self.dist.nonfinite[k] = (p != u64::MAX).then_some(p as usize);
                }
            }
        }
        if !any_failure {
            return;
        }
        let mut out = Out::default();
        for (k, s) in self.subs.iter_mut().enumerate() {
            if self.dist.owns(k) && s.failure.is_some() {
                out.u64(k as u64);
                let e = s.failure.take();
                out.error(e.as_ref());
                s.failure = e;
            }
        }
        for (r, buf) in comm.all_gather(&out.0).iter().enumerate() {
            if r == comm.rank() {
                continue;
            }
            let mut inp = In(buf);
            while !inp.0.is_empty() {
                let k = inp.u64() as usize;
                self.subs[k].failure = inp.error();
            }
        }
    }

    /// Whether any substructure satisfies `test`: in one process over all of them; distributed,
    /// each rank tests the ones it owns and the answers are combined (all ranks call this at the
    /// same step, since its callers' conditions are replicated).
    pub(super) fn any_substructure(&mut self, test: impl Fn(&Substructure) -> bool) -> bool {
        if !self.dist.active() {
            return self.subs.iter().any(test);
        }
        let mine = self
            .subs
            .iter()
            .enumerate()
            .any(|(k, s)| self.dist.owns(k) && test(s));
        let comm = Arc::clone(self.dist.comm.as_ref().expect("active"));
        self.dist.stats.event_exchanges += 1;
        comm.all_gather(&[u8::from(mine)])
            .iter()
            .any(|b| b.first() == Some(&1))
    }

    /// The first non-finite particle of substructure `k` (the guard of [`Model::check_finite`]):
    /// its own body's if this rank owns it, else the owner's answer of this step's exchange.
    pub(super) fn substructure_nonfinite(&self, k: usize) -> Option<usize> {
        if self.dist.owns(k) {
            first_nonfinite(&self.subs[k])
        } else {
            self.dist.nonfinite.get(k).copied().flatten()
        }
    }

    /// Every owner's substructure states (PD state vectors; the equilibrium update log) to every
    /// rank, after the bodies are synced: between two advances every rank holds the whole model.
    pub(super) fn gather_substructures(&mut self) -> Result<()> {
        if !self.dist.active() || self.subs.is_empty() {
            return Ok(());
        }
        let mut out = Out::default();
        for (k, s) in self.subs.iter().enumerate() {
            if !self.dist.owns(k) {
                continue;
            }
            out.u64(k as u64);
            let st = s.body().state_vectors();
            out.vec2s(&st.displacements);
            out.vec2s(&st.velocities);
            out.vec2s(&st.previous_forces);
            out.vec2s(&st.forces);
            out.u64(u64::from(st.started));
            out.f64(st.damping);
            out.pairs(&st.broken);
            out.pairs(&st.softened);
            out.u64(st.max_stretch.len() as u64);
            for &v in &st.max_stretch {
                out.f64(v);
            }
            match s.region() {
                Some(r) => {
                    out.u64(1);
                    out.region_log(&r.update_log());
                }
                None => out.u64(0),
            }
        }
        let comm = Arc::clone(self.dist.comm.as_ref().expect("active"));
        let all = comm.all_gather(&out.0);
        self.dist.stats.state_exchanges += 1;
        self.dist.stats.state_bytes += out.0.len() as u64;
        for (r, buf) in all.iter().enumerate() {
            if r == comm.rank() {
                continue;
            }
            let mut inp = In(buf);
            while !inp.0.is_empty() {
                let k = inp.u64() as usize;
                let st = PdState {
                    displacements: inp.vec2s(),
                    velocities: inp.vec2s(),
                    previous_forces: inp.vec2s(),
                    forces: inp.vec2s(),
                    started: inp.u64() != 0,
                    damping: inp.f64(),
                    broken: inp.pairs(),
                    softened: inp.pairs(),
                    max_stretch: {
                        let n = inp.u64() as usize;
                        (0..n).map(|_| inp.f64()).collect()
                    },
                };
                let log = (inp.u64() == 1).then(|| inp.region_log());
                let s = &mut self.subs[k];
                s.body_mut().restore_state(&st)?;
                if let Some(log) = log {
                    let key = s.elements().to_vec();
                    match self.dist.stale.iter_mut().find(|(e, _)| *e == key) {
                        Some(entry) => entry.1 = log,
                        None => self.dist.stale.push((key, log)),
                    }
                }
            }
        }
        Ok(())
    }
}

/// The first particle of `s` whose displacement is not finite.
fn first_nonfinite(s: &Substructure) -> Option<usize> {
    s.body()
        .displacements()
        .iter()
        .position(|u| !(u[0].is_finite() && u[1].is_finite()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assignment_balances_cost_deterministically() {
        // LPT: 10 -> r0, 7 -> r1, 5 -> r1 (7 < 10), 4 -> r0 (10 < 12), 1 -> r1 (12 < 14)
        let owners = assign_owners(&[5, 10, 1, 7, 4], 2);
        assert_eq!(owners, vec![1, 0, 1, 1, 0]);
        // loads: r0 = 10 + 4 = 14, r1 = 7 + 5 + 1 = 13
        assert_eq!(assign_owners(&[3, 3, 3], 3), vec![0, 1, 2]);
        assert_eq!(assign_owners(&[3, 3], 1), vec![0, 0]);
        assert_eq!(assign_owners(&[], 4), Vec::<usize>::new());
    }

    #[test]
    fn errors_cross_the_exchange_unchanged() {
        let errs = [
            Error::InvalidInput("a".into()),
            Error::Mesh("b".into()),
            Error::TimeStep {
                given: 1.5,
                critical: 0.5,
                what: "c".into(),
            },
            Error::Unsupported("d".into()),
            Error::Instability {
                step: 7,
                message: "e".into(),
            },
            Error::Interrupted,
            Error::Mechanism {
                step: 9,
                message: "f".into(),
            },
            Error::NoSymmetricLinearisation("g".into()),
        ];
        for e in &errs {
            let mut o = Out::default();
            o.error(Some(e));
            o.error(None);
            let mut i = In(&o.0);
            assert_eq!(i.error().map(|x| x.to_string()), Some(e.to_string()));
            assert!(i.error().is_none());
            assert!(i.0.is_empty());
        }
    }
}
