//! A low-latency fork–join team for the per-step parallel phases.
//!
//! One master step of case I costs about 100 µs, and it has one parallel phase (the bond pass, or
//! the substructures side by side). A rayon region pays a worker wake-up (futex) whenever the
//! worker fell asleep during the step's sequential part, which is tens of µs here and left two
//! threads only 1.1–1.55× faster than one (docs/performance.md). The team keeps its workers
//! spinning for a short while after each phase (then yielding, then parked on a condvar), so the
//! next phase starts within a fraction of a µs; work is split into *fixed* contiguous parts (one per
//! thread), so that every reduction the callers do stays in a fixed order and results do not depend
//! on the thread count.
//!
//! Usage mirrors rayon's: [`Team::install`] makes a team current on the calling thread and
//! [`for_each_mut`] runs over a slice on the current team (serially when there is none, or when
//! called from inside a team job: nesting never deadlocks).

use std::cell::{Cell, UnsafeCell};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::{Error, Result};

/// Idle workers spin this long after a job (a master step's sequential part is ~20–50 µs) …
const SPIN_FOR: Duration = Duration::from_micros(300);
/// … then yield the core to other threads, and park on the condvar after this.
const PARK_AFTER: Duration = Duration::from_millis(3);

type Job = dyn Fn(usize) + Sync;

struct Shared {
    /// Bumped once per job; a worker runs the job when it sees a new value.
    epoch: AtomicUsize,
    /// The current job, lifetime-erased: written by the caller before the epoch bump (Release) and
    /// read by workers after seeing it (Acquire); valid until `pending` reaches 0.
    job: UnsafeCell<Option<*const Job>>,
    /// Workers that have not finished the current job.
    pending: AtomicUsize,
    panicked: AtomicBool,
    shutdown: AtomicBool,
    sleepers: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
    /// How long idle threads spin before yielding: 0 when the team has more threads than the
    /// machine has cores (spinning would then take the core from a thread with work).
    spin: Duration,
}

// SAFETY: `job` is written only by the single broadcasting thread while no worker reads it (all
// workers finished the previous job: `pending == 0`), and read by workers only between the epoch
// bump and their `pending` decrement. The pointee is `Sync`.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// A fixed team of `threads` threads: the calling thread plus `threads − 1` workers.
pub struct Team {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    /// Serialises broadcasts (a team runs one job at a time).
    busy: Mutex<()>,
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
        let shared = Arc::new(Shared {
            epoch: AtomicUsize::new(0),
            job: UnsafeCell::new(None),
            pending: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            shutdown: AtomicBool::new(false),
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
                .spawn(move || worker(&sh, tid));
            match spawned {
                Ok(h) => workers.push(h),
                Err(e) => {
                    let team = Team {
                        shared,
                        workers,
                        busy: Mutex::new(()),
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
            busy: Mutex::new(()),
        })
    }

    /// Threads in the team, the caller included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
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

    /// Run `job(tid)` once for every tid in 0..threads, tid 0 on the caller; returns when all are
    /// done. A panic in any part is re-raised here after every part has finished.
    pub fn broadcast(&self, job: &(dyn Fn(usize) + Sync)) {
        let nested = IN_JOB.with(|j| j.get());
        let guard = if nested {
            None
        } else {
            self.busy.try_lock().ok()
        };
        if self.workers.is_empty() || guard.is_none() {
            // Nested or concurrent use: run every part here, in order.
            for tid in 0..self.threads() {
                job(tid);
            }
            return;
        }
        let sh = &*self.shared;
        // SAFETY (lifetime erasure): the pointer is dereferenced only by workers before they
        // decrement `pending`, and this function does not return before `pending == 0`.
        let ptr: *const Job =
            unsafe { std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const Job>(job) };
        unsafe { *sh.job.get() = Some(ptr) };
        sh.pending.store(self.workers.len(), Ordering::SeqCst);
        sh.epoch.fetch_add(1, Ordering::SeqCst);
        if sh.sleepers.load(Ordering::SeqCst) > 0 {
            let _g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
            sh.wake.notify_all();
        }
        let mine = run_part(job, 0);
        wait_until(sh.spin, || sh.pending.load(Ordering::Acquire) == 0);
        unsafe { *sh.job.get() = None };
        drop(guard);
        let worker_panicked = sh.panicked.swap(false, Ordering::SeqCst);
        if let Err(p) = mine {
            resume_unwind(p);
        }
        if worker_panicked {
            panic!("a pdnsm worker thread panicked");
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

fn run_part(job: &(dyn Fn(usize) + Sync + '_), tid: usize) -> std::thread::Result<()> {
    IN_JOB.with(|j| j.set(true));
    let r = catch_unwind(AssertUnwindSafe(|| job(tid)));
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

fn worker(sh: &Shared, tid: usize) {
    let mut seen = 0usize;
    loop {
        // Wait for a new epoch: spin, then yield, then park.
        let start = Instant::now();
        let mut spins = 0u32;
        loop {
            let e = sh.epoch.load(Ordering::Acquire);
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
            if idle > PARK_AFTER {
                let mut g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
                sh.sleepers.fetch_add(1, Ordering::SeqCst);
                while sh.epoch.load(Ordering::SeqCst) == seen && !sh.shutdown.load(Ordering::SeqCst)
                {
                    g = sh.wake.wait(g).unwrap_or_else(|e| e.into_inner());
                }
                sh.sleepers.fetch_sub(1, Ordering::SeqCst);
            } else if idle > sh.spin {
                std::thread::yield_now();
            }
        }
        // SAFETY: see `Shared::job`.
        let job = unsafe { (*sh.job.get()).map(|p| &*p) };
        if let Some(job) = job {
            if run_part(job, tid).is_err() {
                sh.panicked.store(true, Ordering::SeqCst);
            }
        }
        sh.pending.fetch_sub(1, Ordering::Release);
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
/// thread (balanced by count), so which thread does what depends only on the lengths.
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
    team.broadcast(&|tid| {
        if let Some(p) = parts.get(tid) {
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
        let team = Team::new(2).unwrap();
        let mut ids = vec![None; 2];
        team.install(|| {
            for_each_mut(&mut ids, |id| *id = Some(std::thread::current().id()));
        });
        assert_ne!(ids[0], ids[1]);
        assert_eq!(ids[0], Some(std::thread::current().id()));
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
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.install(|| {
                for_each_mut(&mut v, |x| {
                    if *x == 1 {
                        panic!("boom");
                    }
                    *x = 7;
                })
            })
        }));
        assert!(r.is_err());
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
