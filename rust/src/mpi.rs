//! MPI (feature `mpi`, issue 15): the one owner of MPI_Init / MPI_Finalize in the process, and
//! [`World`], the [`Collective`] of the distributed model over `MPI_COMM_WORLD` (rsmpi over the
//! system's MPI library; docs/decisions.md "MPI").
//!
//! [`init`] initialises MPI once (thread level "serialized": only the thread that advances the
//! model calls MPI; the thread team never does) and [`finalize`] finalises it; the Python layer
//! calls them from `pdnsm_rs.mpi` (finalize from an `atexit` hook, so that `mpirun` sees a proper
//! exit). Nothing else in the crate calls MPI directly.

use std::sync::Mutex;

use mpi::datatype::PartitionMut;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::Count;

use crate::coupling::Collective;
use crate::{Error, Result};

/// The MPI universe while MPI is initialised (dropping it finalises MPI).
struct Held(#[allow(dead_code)] mpi::environment::Universe);
// SAFETY: the universe is only created and dropped under the mutex, from the thread that called
// `init` (MPI initialised at the "serialized" level allows calls from any one thread at a time).
unsafe impl Send for Held {}

static UNIVERSE: Mutex<Option<Held>> = Mutex::new(None);

/// Initialise MPI (once per process; later calls only report): returns (rank, size) of
/// `MPI_COMM_WORLD`. Errors if MPI was finalised already.
pub fn init() -> Result<(usize, usize)> {
    let mut held = UNIVERSE.lock().unwrap_or_else(|e| e.into_inner());
    if held.is_none() {
        if mpi::environment::is_finalized() {
            return Err(Error::Unsupported(
                "MPI was finalised already in this process".into(),
            ));
        }
        let (universe, _) =
            mpi::initialize_with_threading(mpi::Threading::Serialized).ok_or_else(|| {
                Error::Unsupported(
                    "MPI is initialised by another library in this process; pdnsm owns MPI_Init"
                        .into(),
                )
            })?;
        *held = Some(Held(universe));
    }
    let w = SimpleCommunicator::world();
    Ok((w.rank() as usize, w.size() as usize))
}

/// Whether MPI is initialised (by [`init`]) and not finalised.
pub fn initialized() -> bool {
    UNIVERSE.lock().map(|h| h.is_some()).unwrap_or(false)
}

/// Finalise MPI if [`init`] initialised it (idempotent).
pub fn finalize() {
    let mut held = UNIVERSE.lock().unwrap_or_else(|e| e.into_inner());
    held.take();
}

/// End every rank of the job with `code` (`MPI_Abort`): a rank that cannot continue.
pub fn abort(code: i32) -> ! {
    SimpleCommunicator::world().abort(code)
}

/// `MPI_COMM_WORLD` as the distributed model's [`Collective`].
pub struct World {
    comm: SimpleCommunicator,
    rank: usize,
    size: usize,
}

// SAFETY: MPI is initialised at the "serialized" level and the model calls its collectives from
// the one thread that advances it (never from the thread team's workers).
unsafe impl Send for World {}
unsafe impl Sync for World {}

impl World {
    /// The world communicator; MPI must be initialised ([`init`]).
    pub fn new() -> Result<World> {
        if !initialized() {
            return Err(Error::Unsupported(
                "MPI is not initialised (pdnsm_rs.mpi.init)".into(),
            ));
        }
        let comm = SimpleCommunicator::world();
        let (rank, size) = (comm.rank() as usize, comm.size() as usize);
        Ok(World { comm, rank, size })
    }

    /// `MPI_Barrier`.
    pub fn barrier(&self) {
        self.comm.barrier();
    }
}

impl Collective for World {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.size
    }
    fn all_gather_sized(&self, mine: &[u8], sizes: &[usize]) -> Vec<Vec<u8>> {
        let counts: Vec<Count> = sizes
            .iter()
            .map(|&n| Count::try_from(n + 1).expect("an exchange below 2 GiB"))
            .collect();
        self.gather_counted(mine, counts)
    }

    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        let n = Count::try_from(mine.len() + 1).expect("an exchange below 2 GiB");
        let mut counts: Vec<Count> = vec![0; self.size];
        self.comm.all_gather_into(&n, &mut counts[..]);
        self.gather_counted(mine, counts)
    }
}

impl World {
    /// The all-gather of `mine` with every rank's count known (`counts`, each with the marker).
    fn gather_counted(&self, mine: &[u8], counts: Vec<Count>) -> Vec<Vec<u8>> {
        // Every rank sends at least one byte (a leading marker): Open MPI refuses an all-gather
        // whose buffers are all empty (MPI_ERR_ARG).
        let mut send = Vec::with_capacity(mine.len() + 1);
        send.push(1u8);
        send.extend_from_slice(mine);
        let mut displs: Vec<Count> = Vec::with_capacity(self.size);
        let mut total: Count = 0;
        for &c in &counts {
            displs.push(total);
            total += c;
        }
        let mut buf = vec![0u8; total as usize];
        {
            let mut part = PartitionMut::new(&mut buf[..], &counts[..], &displs[..]);
            self.comm.all_gather_varcount_into(&send[..], &mut part);
        }
        counts
            .iter()
            .zip(&displs)
            .map(|(&c, &d)| buf[d as usize + 1..(d + c) as usize].to_vec())
            .collect()
    }
}
