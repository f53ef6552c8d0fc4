//! A low-latency fork–join team for the per-step parallel phases, which steps aside when the
//! machine is busy.
//!
//! One master step of case I costs about 100 µs, and it has three short parallel phases (the bond
//! pass, its spill, the ADR update). A rayon region pays a worker wake-up (futex) whenever the
//! worker fell asleep during the step's sequential part, which is tens of µs here and left two
//! threads only 1.1–1.55× faster than one (docs/performance.md). The team keeps its workers
//! spinning for a short while after each phase (then yielding, then parked on a condvar), so the
//! next phase starts within a fraction of a µs; work is split into *fixed* contiguous parts (one per
//! thread), so that every reduction the callers do stays in a fixed order and results do not depend
//! on the thread count.
//!
//! **A busy machine** (issue 16; docs/decisions.md, "Threads on a busy machine"). When other
//! processes want the cores, a worker is often descheduled, and a phase that waits for it waits a
//! whole scheduler time slice (ms, against a 30 µs phase). Two rules keep the team from losing to
//! one thread then:
//!
//! - *Parts are claimed, not assigned.* The caller takes part 0, each worker the next unclaimed
//!   part; a caller that has finished its own part takes the parts no worker has started. The
//!   parts themselves (their boundaries) stay fixed, and every part's work is independent of the
//!   thread that does it, so the results stay bitwise the same.
//! - *A starved team runs serially for a while.* The caller measures, per phase, the time it lost
//!   to its workers (parts it had to take over, and waiting for a worker beyond its own part's
//!   length). When that loss exceeds `STARVED_SHARE` of the phases' time over a window, the
//!   team runs every part on the caller, with the workers parked (they then take no CPU from
//!   anyone), for a back-off that doubles with every starved probe (`BACKOFF_MIN` up to
//!   `BACKOFF_MAX`) and halves with every good window; then it tries the workers again.
//!
//! Usage mirrors rayon's: [`Team::install`] makes a team current on the calling thread and
//! [`for_each_mut`] runs over a slice on the current team (serially when there is none, or when
//! called from inside a team job: nesting never deadlocks).

use std::cell::{Cell, UnsafeCell};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::{Error, Result};

/// Idle workers spin this long after a job (a master step's sequential part is ~20–50 µs) …
const SPIN_FOR: Duration = Duration::from_micros(300);
/// … then yield the core to other threads, and park on the condvar after this.
const PARK_AFTER: Duration = Duration::from_millis(3);
/// Most threads (and so parts) of one team: the claim word holds the part counts in 16 bits.
pub const MAX_TEAM_THREADS: usize = 4096;

/// A window of this many parallel phases decides whether the team is starved …
const WINDOW: u32 = 256;
/// … which it is when the time lost to late workers exceeds this share of the window's phases.
const STARVED_SHARE: f64 = 0.2;
/// The first serial period after a starved window; it doubles while the probes stay starved …
const BACKOFF_MIN: Duration = Duration::from_millis(20);
/// … up to this.
const BACKOFF_MAX: Duration = Duration::from_millis(1000);

type Job = dyn Fn(usize) + Sync;

/// The claim word: epoch (high 32 bits) | parts of the job (16 bits) | next part to claim (16 bits).
fn claim_word(epoch: u64, parts: usize, next: usize) -> u64 {
    (epoch << 32) | ((parts as u64) << 16) | next as u64
}

fn claim_fields(c: u64) -> (u64, usize, usize) {
    (
        c >> 32,
        ((c >> 16) & 0xffff) as usize,
        (c & 0xffff) as usize,
    )
}

struct Shared {
    /// See [`claim_word`]. A new epoch publishes a job; a thread owns part `next` once its CAS
    /// from `next` to `next + 1` (in the same epoch) succeeds.
    claim: AtomicU64,
    /// The current job, lifetime-erased: written by the caller before the epoch is published
    /// (Release) and read by a worker only after it claimed a part of that epoch (Acquire); valid
    /// until every part is done, which the caller waits for.
    job: UnsafeCell<Option<*const Job>>,
    /// Parts of the current job finished by workers.
    done: AtomicUsize,
    panicked: AtomicBool,
    shutdown: AtomicBool,
    /// Workers park at once instead of spinning (the team runs serially for a while).
    quiet: AtomicBool,
    sleepers: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
    /// How long idle threads spin before yielding: 0 when the team has more threads than the
    /// machine has cores (spinning would then take the core from a thread with work).
    spin: Duration,
}

// SAFETY: `job` is written only by the single broadcasting thread while no worker reads it (no
// part of the previous job is outstanding), and read by a worker only between claiming a part
// and counting it done. The pointee is `Sync`.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// The caller's bookkeeping of how much its workers help (docs/decisions.md, "Threads on a busy
/// machine"). Pure arithmetic on measured times, so that it can be tested on its own.
#[derive(Debug, Clone)]
struct Adapt {
    /// Run serially until then.
    serial_until: Option<Instant>,
    /// The next serial period.
    backoff: Duration,
    /// The window so far: parallel phases, their time, and the time lost to late workers.
    phases: u32,
    total: Duration,
    lost: Duration,
    /// The window follows a serial period (a probe).
    probing: bool,
    /// Counters for tests and reports.
    parallel_phases: u64,
    serial_phases: u64,
    starved_windows: u64,
}

impl Adapt {
    fn new() -> Adapt {
        Adapt {
            serial_until: None,
            backoff: BACKOFF_MIN,
            phases: 0,
            total: Duration::ZERO,
            lost: Duration::ZERO,
            probing: false,
            parallel_phases: 0,
            serial_phases: 0,
            starved_windows: 0,
        }
    }

    /// Whether the next phase runs serially.
    fn serial(&mut self, now: Instant) -> bool {
        match self.serial_until {
            Some(t) if now < t => true,
            Some(_) => {
                self.serial_until = None;
                self.probing = true;
                false
            }
            None => false,
        }
    }

    /// One parallel phase: `total` its time, `own` the caller's own part, `taken` the time the
    /// caller spent on parts a worker had not started, `wait` its wait for the workers after
    /// that. Returns the serial period to start now, if the window shows a starved team.
    fn observe(
        &mut self,
        now: Instant,
        total: Duration,
        own: Duration,
        taken: Duration,
        wait: Duration,
    ) -> Option<Duration> {
        self.parallel_phases += 1;
        self.phases += 1;
        self.total += total;
        // Waiting up to the caller's own part's length is the normal imbalance of two halves.
        self.lost += taken + wait.saturating_sub(own);
        let starved = self.lost.as_secs_f64() > STARVED_SHARE * self.total.as_secs_f64();
        // A window ends after WINDOW phases, or early when a worker has clearly stalled it.
        let early = starved && self.lost > Duration::from_millis(2) && self.phases >= 8;
        if self.phases < WINDOW && !early {
            return None;
        }
        let probing = self.probing;
        self.phases = 0;
        self.total = Duration::ZERO;
        self.lost = Duration::ZERO;
        self.probing = false;
        if !starved {
            // a good window: the back-off decays (a busy machine that stays busy keeps it long)
            self.backoff = (self.backoff / 2).max(BACKOFF_MIN);
            return None;
        }
        self.starved_windows += 1;
        if probing {
            self.backoff = (self.backoff * 2).min(BACKOFF_MAX);
        }
        self.serial_until = Some(now + self.backoff);
        Some(self.backoff)
    }
}

/// Process-wide counters of every team (for `_core.team_stats()` and the benchmarks).
static ALL_PARALLEL: AtomicU64 = AtomicU64::new(0);
static ALL_SERIAL: AtomicU64 = AtomicU64::new(0);
static ALL_STARVED: AtomicU64 = AtomicU64::new(0);
static ALL_TAKEN: AtomicU64 = AtomicU64::new(0);

/// The phases of all teams of this process so far: (parallel, serial because starved, starved
/// windows, parts the callers took over from late workers).
pub fn process_stats() -> (u64, u64, u64, u64) {
    (
        ALL_PARALLEL.load(Ordering::Relaxed),
        ALL_SERIAL.load(Ordering::Relaxed),
        ALL_STARVED.load(Ordering::Relaxed),
        ALL_TAKEN.load(Ordering::Relaxed),
    )
}

/// How a team's phases ran so far (for tests and benchmarks).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TeamStats {
    /// Phases that ran on the workers and the caller.
    pub parallel_phases: u64,
    /// Phases the caller ran alone because the team was starved.
    pub serial_phases: u64,
    /// Windows that found the team starved.
    pub starved_windows: u64,
}

/// A fixed team of `threads` threads: the calling thread plus `threads − 1` workers.
pub struct Team {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    /// Serialises broadcasts (a team runs one job at a time), with the caller's bookkeeping.
    busy: Mutex<Adapt>,
    /// Epoch of the last job published.
    epoch: AtomicU64,
}

thread_local! {
    static CURRENT: Cell<*const Team> = const { Cell::new(std::ptr::null()) };
    static IN_JOB: Cell<bool> = const { Cell::new(false) };
}

impl Team {
    /// Spawn a team of `threads` threads (0: one per available core).
    pub fn new(threads: usize) -> Result<Team> {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = if threads == 0 { cores } else { threads };
        if threads > MAX_TEAM_THREADS {
            return Err(Error::InvalidInput(format!(
                "a team of {threads} threads: at most {MAX_TEAM_THREADS}"
            )));
        }
        let shared = Arc::new(Shared {
            claim: AtomicU64::new(0),
            job: UnsafeCell::new(None),
            done: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            shutdown: AtomicBool::new(false),
            quiet: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
            spin: if threads > cores {
                Duration::ZERO
            } else {
                SPIN_FOR
            },
        });
        let mut workers = Vec::with_capacity(threads - 1);
        for tid in 1..threads {
            let sh = Arc::clone(&shared);
            let spawned = std::thread::Builder::new()
                .name(format!("pdnsm-worker-{tid}"))
                .spawn(move || worker(&sh));
            match spawned {
                Ok(h) => workers.push(h),
                Err(e) => {
                    let team = Team {
                        shared,
                        workers,
                        busy: Mutex::new(Adapt::new()),
                        epoch: AtomicU64::new(0),
                    };
                    drop(team); // joins the workers already started
                    return Err(Error::InvalidInput(format!(
                        "could not start worker thread {tid} of {threads}: {e}"
                    )));
                }
            }
        }
        Ok(Team {
            shared,
            workers,
            busy: Mutex::new(Adapt::new()),
            epoch: AtomicU64::new(0),
        })
    }

    /// Threads in the team, the caller included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// How the team's phases ran so far.
    pub fn stats(&self) -> TeamStats {
        let a = self.busy.lock().unwrap_or_else(|e| e.into_inner());
        TeamStats {
            parallel_phases: a.parallel_phases,
            serial_phases: a.serial_phases,
            starved_windows: a.starved_windows,
        }
    }

    /// Run `f` with this team current on the calling thread (cf. rayon's `install`).
    pub fn install<R>(&self, f: impl FnOnce() -> R) -> R {
        struct Restore(*const Team);
        impl Drop for Restore {
            fn drop(&mut self) {
                CURRENT.with(|c| c.set(self.0));
            }
        }
        let _restore = Restore(CURRENT.with(|c| c.replace(self as *const Team)));
        f()
    }

    /// Run `job(part)` once for every part in 0..threads; returns when all are done. Part 0 runs
    /// on the caller; the others on whichever thread claims them first (the caller takes those no
    /// worker has started once its own is done). A panic in any part is re-raised here after
    /// every part has finished.
    pub fn broadcast(&self, job: &(dyn Fn(usize) + Sync)) {
        self.broadcast_parts(self.threads(), job);
    }

    fn broadcast_parts(&self, parts: usize, job: &(dyn Fn(usize) + Sync)) {
        let nested = IN_JOB.with(|j| j.get());
        let guard = if nested || self.workers.is_empty() || parts < 2 {
            None
        } else {
            self.busy.try_lock().ok()
        };
        let Some(mut adapt) = guard else {
            // Nested or concurrent use: run every part here, in order.
            for p in 0..parts {
                job(p);
            }
            return;
        };
        let sh = &*self.shared;
        let t0 = Instant::now();
        if adapt.serial(t0) {
            adapt.serial_phases += 1;
            ALL_SERIAL.fetch_add(1, Ordering::Relaxed);
            drop(adapt);
            let r = run_parts_serially(job, parts);
            if let Err(p) = r {
                resume_unwind(p);
            }
            return;
        }
        sh.quiet.store(false, Ordering::SeqCst);
        // SAFETY (lifetime erasure): the pointer is dereferenced only by workers that claimed a
        // part, before they count it done, and this function does not return before every part
        // is done.
        let ptr: *const Job =
            unsafe { std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const Job>(job) };
        unsafe { *sh.job.get() = Some(ptr) };
        sh.done.store(0, Ordering::SeqCst);
        let epoch = self.epoch.fetch_add(1, Ordering::Relaxed) + 1;
        // part 0 is the caller's: the next part to claim is 1
        sh.claim
            .store(claim_word(epoch & 0xffff_ffff, parts, 1), Ordering::SeqCst);
        if sh.sleepers.load(Ordering::SeqCst) > 0 {
            let _g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
            sh.wake.notify_all();
        }
        let mut result = run_part(job, 0);
        let t_own = Instant::now();
        // Parts no worker has started: take them.
        let mut mine = 1usize;
        while let Some(p) = try_claim(sh, epoch & 0xffff_ffff) {
            let r = run_part(job, p);
            if result.is_ok() {
                result = r;
            }
            mine += 1;
        }
        let t_taken = Instant::now();
        wait_until(sh.spin, || sh.done.load(Ordering::Acquire) + mine == parts);
        let t_end = Instant::now();
        unsafe { *sh.job.get() = None };
        let worker_panicked = sh.panicked.swap(false, Ordering::SeqCst);
        ALL_PARALLEL.fetch_add(1, Ordering::Relaxed);
        if mine > 1 {
            ALL_TAKEN.fetch_add(mine as u64 - 1, Ordering::Relaxed);
        }
        if adapt
            .observe(
                t_end,
                t_end - t0,
                t_own - t0,
                t_taken - t_own,
                t_end - t_taken,
            )
            .is_some()
        {
            sh.quiet.store(true, Ordering::SeqCst);
            ALL_STARVED.fetch_add(1, Ordering::Relaxed);
        }
        drop(adapt);
        if let Err(p) = result {
            resume_unwind(p);
        }
        if worker_panicked {
            panic!("a pdnsm worker thread panicked");
        }
    }
}

/// Every part on the calling thread, in order; the first panic is re-raised after all ran.
fn run_parts_serially(job: &(dyn Fn(usize) + Sync), parts: usize) -> std::thread::Result<()> {
    let mut result = Ok(());
    for p in 0..parts {
        let r = run_part(job, p);
        if result.is_ok() {
            result = r;
        }
    }
    result
}

/// Claim the next unclaimed part of the job of `epoch`, if there is one.
fn try_claim(sh: &Shared, epoch: u64) -> Option<usize> {
    let mut c = sh.claim.load(Ordering::Acquire);
    loop {
        let (e, parts, next) = claim_fields(c);
        if e != epoch || next >= parts {
            return None;
        }
        match sh
            .claim
            .compare_exchange_weak(c, c + 1, Ordering::AcqRel, Ordering::Acquire)
        {
            Ok(_) => return Some(next),
            Err(now) => c = now,
        }
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        let sh = &*self.shared;
        sh.shutdown.store(true, Ordering::SeqCst);
        {
            let _g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
            sh.wake.notify_all();
        }
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

fn run_part(job: &(dyn Fn(usize) + Sync + '_), part: usize) -> std::thread::Result<()> {
    IN_JOB.with(|j| j.set(true));
    let r = catch_unwind(AssertUnwindSafe(|| job(part)));
    IN_JOB.with(|j| j.set(false));
    r
}

/// Spin for `spin`, then yield; `done` is polled throughout.
fn wait_until(spin: Duration, done: impl Fn() -> bool) {
    let start = Instant::now();
    let mut spins = 0u32;
    while !done() {
        spins = spins.wrapping_add(1);
        if spins % 128 == 0 && start.elapsed() > spin {
            std::thread::yield_now();
        } else {
            std::hint::spin_loop();
        }
    }
}

fn worker(sh: &Shared) {
    let mut seen = 0u64;
    loop {
        // Wait for a new epoch: spin, then yield, then park (at once when the team is quiet).
        let start = Instant::now();
        let mut spins = 0u32;
        loop {
            let e = claim_fields(sh.claim.load(Ordering::Acquire)).0;
            if e != seen {
                seen = e;
                break;
            }
            if sh.shutdown.load(Ordering::Acquire) {
                return;
            }
            spins = spins.wrapping_add(1);
            if spins % 128 != 0 {
                std::hint::spin_loop();
                continue;
            }
            let idle = start.elapsed();
            if idle > PARK_AFTER || sh.quiet.load(Ordering::Relaxed) {
                let mut g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
                sh.sleepers.fetch_add(1, Ordering::SeqCst);
                while claim_fields(sh.claim.load(Ordering::SeqCst)).0 == seen
                    && !sh.shutdown.load(Ordering::SeqCst)
                {
                    g = sh.wake.wait(g).unwrap_or_else(|e| e.into_inner());
                }
                sh.sleepers.fetch_sub(1, Ordering::SeqCst);
            } else if idle > sh.spin {
                std::thread::yield_now();
            }
        }
        // Claim parts of this epoch until none is left.
        while let Some(p) = try_claim(sh, seen) {
            // SAFETY: see `Shared::job`: the part is claimed and not yet counted done.
            let job = unsafe { (*sh.job.get()).map(|p| &*p) };
            if let Some(job) = job {
                if run_part(job, p).is_err() {
                    sh.panicked.store(true, Ordering::SeqCst);
                }
            }
            sh.done.fetch_add(1, Ordering::Release);
        }
    }
}

/// Threads of the current team (1 with none, or inside a team job).
pub fn current_threads() -> usize {
    if IN_JOB.with(|j| j.get()) {
        return 1;
    }
    let t = CURRENT.with(|c| c.get());
    if t.is_null() {
        1
    } else {
        // SAFETY: CURRENT points to a team alive for the whole `install` scope that set it.
        unsafe { (*t).threads() }
    }
}

/// `f` on every item, on the current team: the slice is cut into one fixed contiguous part per
/// thread (balanced by count), so the parts depend only on the lengths; which thread runs a part
/// may vary (a late worker's part is taken over), which cannot change a result: each item is
/// updated on its own.
pub fn for_each_mut<J: Send, F: Fn(&mut J) + Sync>(items: &mut [J], f: F) {
    let t = current_threads().min(items.len());
    if t < 2 {
        items.iter_mut().for_each(f);
        return;
    }
    // SAFETY: as in `current_threads`.
    let team = unsafe { &*CURRENT.with(|c| c.get()) };
    let n = items.len();
    let mut parts: Vec<Mutex<&mut [J]>> = Vec::with_capacity(t);
    let mut rest = items;
    for k in 0..t {
        let len = n * (k + 1) / t - n * k / t;
        let (a, b) = rest.split_at_mut(len);
        parts.push(Mutex::new(a));
        rest = b;
    }
    team.broadcast_parts(t, &|part| {
        if let Some(p) = parts.get(part) {
            let mut g = p.lock().unwrap_or_else(|e| e.into_inner());
            g.iter_mut().for_each(&f);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_is_visited_once_on_any_team() {
        for threads in [1, 2, 3, 5] {
            let team = Team::new(threads).unwrap();
            assert_eq!(team.threads(), threads);
            for n in [0, 1, 2, 3, 7, 64] {
                let mut v: Vec<u64> = (0..n).collect();
                team.install(|| for_each_mut(&mut v, |x| *x = *x * 3 + 1));
                let want: Vec<u64> = (0..n).map(|x| x * 3 + 1).collect();
                assert_eq!(v, want, "{threads} threads, {n} items");
            }
        }
    }

    #[test]
    fn parts_run_on_distinct_threads() {
        // Part 0 (the caller's) waits until part 1 has run: only a worker can have run it.
        let team = Team::new(2).unwrap();
        let ran = AtomicBool::new(false);
        let mut ids = [None; 2];
        team.install(|| {
            let cells: Vec<Mutex<&mut Option<std::thread::ThreadId>>> =
                ids.iter_mut().map(Mutex::new).collect();
            team.broadcast(&|part| {
                if part == 0 {
                    let t0 = Instant::now();
                    while !ran.load(Ordering::Acquire) {
                        assert!(t0.elapsed() < Duration::from_secs(30), "no worker came");
                        std::thread::yield_now();
                    }
                } else {
                    ran.store(true, Ordering::Release);
                }
                **cells[part].lock().unwrap() = Some(std::thread::current().id());
            });
        });
        assert_ne!(ids[0], ids[1]);
        assert_eq!(ids[0], Some(std::thread::current().id()));
    }

    #[test]
    fn the_claim_word_round_trips() {
        for (e, p, n) in [
            (0, 0, 0),
            (1, 2, 1),
            (0xffff_ffff, 4096, 4096),
            (7, 65535, 3),
        ] {
            assert_eq!(claim_fields(claim_word(e, p, n)), (e, p, n));
        }
        // claiming adds one to `next` without touching the other fields
        assert_eq!(claim_fields(claim_word(9, 5, 2) + 1), (9, 5, 3));
    }

    fn us(x: u64) -> Duration {
        Duration::from_micros(x)
    }

    #[test]
    fn a_balanced_team_is_never_judged_starved() {
        let mut a = Adapt::new();
        let t = Instant::now();
        // 30 µs phases, the worker up to 10 % slower than the caller's 15 µs, small spill phases
        // taken over now and then: well below the starved share
        for k in 0..10 * WINDOW {
            let taken = if k % 3 == 0 { us(1) } else { Duration::ZERO };
            assert_eq!(a.observe(t, us(30), us(15), taken, us(16)), None);
            assert!(!a.serial(t));
        }
        assert_eq!(a.starved_windows, 0);
    }

    #[test]
    fn a_starved_team_backs_off_and_probes_again() {
        let mut a = Adapt::new();
        let mut t = Instant::now();
        // the worker never comes: the caller takes every other part (half of each phase lost)
        let mut serial_for = None;
        for _ in 0..WINDOW {
            serial_for = a.observe(t, us(60), us(30), us(30), Duration::ZERO);
            if serial_for.is_some() {
                break;
            }
        }
        assert_eq!(serial_for, Some(BACKOFF_MIN));
        assert!(a.serial(t), "serial right after a starved window");
        assert!(a.serial(t + BACKOFF_MIN / 2));
        // the period ends: the next phase probes the workers; a starved probe doubles the back-off
        t += BACKOFF_MIN;
        assert!(!a.serial(t));
        let mut next = None;
        while next.is_none() {
            next = a.observe(t, us(60), us(30), us(30), Duration::ZERO);
        }
        assert_eq!(next, Some(2 * BACKOFF_MIN));
        // ... up to BACKOFF_MAX
        for _ in 0..20 {
            t += BACKOFF_MAX;
            assert!(!a.serial(t));
            let mut n = None;
            while n.is_none() {
                n = a.observe(t, us(60), us(30), us(30), Duration::ZERO);
            }
            assert!(n.unwrap() <= BACKOFF_MAX);
        }
        assert_eq!(a.backoff, BACKOFF_MAX);
        // a healthy probe halves it, and every further good window again, down to BACKOFF_MIN
        t += BACKOFF_MAX;
        assert!(!a.serial(t));
        for _ in 0..WINDOW {
            assert_eq!(a.observe(t, us(30), us(15), Duration::ZERO, us(15)), None);
        }
        assert_eq!(a.backoff, BACKOFF_MAX / 2);
        // a window starved right after a good one (no probe) serialises for the current back-off
        let mut n = None;
        while n.is_none() {
            n = a.observe(t, us(60), us(30), us(30), Duration::ZERO);
        }
        assert_eq!(n, Some(BACKOFF_MAX / 2));
        t += BACKOFF_MAX;
        assert!(!a.serial(t));
        for _ in 0..20 * WINDOW {
            assert_eq!(a.observe(t, us(30), us(15), Duration::ZERO, us(15)), None);
        }
        assert_eq!(a.backoff, BACKOFF_MIN);
    }

    #[test]
    fn one_stalled_phase_ends_the_window_early() {
        let mut a = Adapt::new();
        let t = Instant::now();
        for _ in 0..8 {
            assert_eq!(a.observe(t, us(30), us(15), Duration::ZERO, us(15)), None);
        }
        // a worker descheduled inside its part: the caller waits 4 ms for a 15 µs part
        assert_eq!(
            a.observe(t, us(4015), us(15), Duration::ZERO, us(4000)),
            Some(BACKOFF_MIN)
        );
    }

    #[test]
    fn a_serial_period_runs_every_part_on_the_caller() {
        let team = Team::new(3).unwrap();
        team.busy.lock().unwrap().serial_until = Some(Instant::now() + Duration::from_secs(3600));
        let me = std::thread::current().id();
        let mut ids = vec![None; 3];
        team.install(|| for_each_mut(&mut ids, |id| *id = Some(std::thread::current().id())));
        assert!(ids.iter().all(|&id| id == Some(me)));
        let st = team.stats();
        assert_eq!((st.parallel_phases, st.serial_phases), (0, 1));
        // and a panic in a serial phase is re-raised after the other parts ran
        let mut v = vec![0u32, 1, 0];
        assert!(boom_on_ones(&team, &mut v).is_err());
        assert_eq!(v, vec![7, 1, 7]);
    }

    /// `for_each_mut` on `team` setting every item to 7, but panicking on the items equal to 1.
    fn boom_on_ones(team: &Team, v: &mut [u32]) -> std::thread::Result<()> {
        catch_unwind(AssertUnwindSafe(|| {
            team.install(|| {
                for_each_mut(v, |x| {
                    if *x == 1 {
                        panic!("boom");
                    }
                    *x = 7;
                })
            })
        }))
    }

    #[test]
    fn without_a_team_or_nested_it_runs_serially() {
        assert_eq!(current_threads(), 1);
        let team = Team::new(2).unwrap();
        let mut outer = vec![vec![0u32; 4]; 2];
        team.install(|| {
            assert_eq!(current_threads(), 2);
            for_each_mut(&mut outer, |inner| {
                assert_eq!(current_threads(), 1);
                for_each_mut(inner, |x| *x += 1);
            });
        });
        assert!(outer.iter().flatten().all(|&x| x == 1));
        assert_eq!(current_threads(), 1, "install restores the previous team");
    }

    #[test]
    fn an_oversubscribed_team_still_finishes() {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let team = Team::new(4 * cores + 1).unwrap();
        assert_eq!(team.shared.spin, Duration::ZERO);
        let mut v = vec![0u64; 64];
        team.install(|| {
            for _ in 0..200 {
                for_each_mut(&mut v, |x| *x += 1);
            }
        });
        assert!(v.iter().all(|&x| x == 200));
    }

    #[test]
    fn many_short_jobs_and_a_parked_worker() {
        let team = Team::new(2).unwrap();
        let mut v = vec![0u64; 2];
        team.install(|| {
            for _ in 0..20_000 {
                for_each_mut(&mut v, |x| *x += 1);
            }
            std::thread::sleep(PARK_AFTER * 3); // the worker parks
            for_each_mut(&mut v, |x| *x += 1);
        });
        assert_eq!(v, vec![20_001, 20_001]);
    }

    #[test]
    fn a_worker_panic_is_reraised_after_all_parts_finish() {
        let team = Team::new(2).unwrap();
        let mut v = vec![0u32, 1];
        assert!(boom_on_ones(&team, &mut v).is_err());
        assert_eq!(v[0], 7);
        // The team still works afterwards.
        let mut w = vec![1u32; 4];
        team.install(|| for_each_mut(&mut w, |x| *x *= 2));
        assert_eq!(w, vec![2; 4]);
        // Both parts panic: the caller's panic is re-raised, and the worker's flag is cleared
        // with it, so the next healthy call does not report a stale panic.
        let mut both = vec![1u32, 1];
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.install(|| for_each_mut(&mut both, |_| panic!("boom")))
        }));
        assert!(r.is_err());
        let ok = catch_unwind(AssertUnwindSafe(|| {
            team.install(|| for_each_mut(&mut w, |x| *x += 1))
        }));
        assert!(ok.is_ok(), "a stale worker panic leaked into the next call");
        assert_eq!(w, vec![3; 4]);
    }
}
