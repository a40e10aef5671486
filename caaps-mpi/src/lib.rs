//! Population and episode evaluation for caaps over MPI (rsmpi, the `mpi`
//! crate), with the numbers of one machine.
//!
//! The model is SPMD with a replicated trainer: every rank runs the same
//! program on the same config and seeds. Where the program asks an
//! [`Evaluator`] for the fitness of a population, [`MpiEvaluator`] makes it
//! a collective step:
//!
//! 1. rank 0 broadcasts the population and the members' seeds (rank 0 is
//!    the authority: a rank whose own population differs says so);
//! 2. each rank scores its contiguous block of members
//!    ([`block`]: sizes differ by at most one) on its local rayon pool;
//! 3. every rank's block, with a status (the fitnesses, or the error
//!    message), is gathered on every rank (`MPI_Allgatherv`), so every rank
//!    continues from the same fitnesses, or returns the same error naming
//!    the rank where it happened.
//!
//! Every member carries its own seed (`derive_seed`) and a member's
//! fitness does not depend on which members it is batched with, so the
//! result is bit-identical to [`RayonEvaluator`]'s whatever the number of
//! ranks and threads. The evaluation stage's episodes go the same way
//! ([`Evaluator::episodes`]): contiguous blocks of episodes, gathered in
//! order. So does any work of independent items ([`Evaluator::gather`],
//! typed by [`caaps_core::gather_on`]: each item's result encoded by its
//! bits with [`caaps_core::wire`]): the CEM-RL hybrid's gradient members
//! (new parameters and training episodes) and its members' evaluation
//! episodes, which every rank needs whole, since every rank's critic
//! learns from all of them.
//!
//! MPI is fail-stop: an error in an evaluation reaches every rank as an
//! `Err` (no rank waits forever on another), and a rank that dies is
//! noticed by `mpirun`, which ends the job.
//!
//! MPI is called from the thread that called [`init`] only
//! (`MPI_THREAD_FUNNELED`); an [`MpiEvaluator`] used from another thread
//! refuses with an error instead.
//!
//! # Examples
//!
//! Run alone (a singleton MPI job of one rank), or under
//! `mpirun -np N`, with the same output:
//!
//! ```no_run
//! use caaps_core::{Evaluator, FnObjective, RayonEvaluator};
//! let mpi = caaps_mpi::init()?;
//! let ev = mpi.evaluator(None)?;
//! let f = FnObjective::new(1, |x: &[f64], seed| x[0] * seed as f64);
//! let pop: Vec<Vec<f64>> = (0..10).map(|i| vec![i as f64]).collect();
//! let seeds: Vec<u64> = (0..10).collect();
//! assert_eq!(ev.evaluate(&f, &pop, &seeds)?, RayonEvaluator::global().evaluate(&f, &pop, &seeds)?);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::ops::Range;
use std::sync::Mutex;
use std::thread::ThreadId;
use std::time::Instant;

use caaps_core::objective::{check_block, check_items};
use caaps_core::wire::{Wire, WireReader};
use caaps_core::{
    CoreError, EpisodeBlock, EpisodeStats, Evaluator, ItemBlock, Objective, RayonEvaluator, Result,
    gather_on,
};
use mpi::Threading;
use mpi::datatype::PartitionMut;
use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::{Communicator, CommunicatorCollectives, Root};

/// An error on one rank of the job, as every rank reports it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RankError {
    /// The rank where it happened.
    pub rank: usize,
    /// The number of ranks of the job.
    pub size: usize,
    /// The error, as that rank displayed it.
    pub message: String,
}

impl std::fmt::Display for RankError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "MPI rank {} of {}: {}",
            self.rank, self.size, self.message
        )
    }
}

impl std::error::Error for RankError {}

/// Why MPI could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum MpiError {
    /// `MPI_Init_thread` had already been called in this process.
    #[error("MPI is already initialised in this process (caaps_mpi::init is called once)")]
    AlreadyInitialised,
    /// The MPI library cannot call MPI from the main thread while other
    /// threads run (the rayon pools need `MPI_THREAD_FUNNELED`).
    #[error("the MPI library offers thread level {got:?}; caaps needs Funneled or more")]
    Threading {
        /// The level the library offered.
        got: Threading,
    },
}

/// This process' MPI environment: initialised by [`init`], finalised when
/// dropped (keep it alive as long as any [`MpiEvaluator`] is used).
pub struct Mpi {
    _universe: Universe,
    thread: ThreadId,
    rank: usize,
    size: usize,
}

/// Initialises MPI (`MPI_THREAD_FUNNELED`: MPI is called from this thread
/// only, rayon's threads never call it). Without `mpirun` the process is a
/// job of one rank.
///
/// # Errors
///
/// [`MpiError`] when MPI was initialised before or offers too low a thread
/// level.
pub fn init() -> std::result::Result<Mpi, MpiError> {
    let (universe, got) =
        mpi::initialize_with_threading(Threading::Funneled).ok_or(MpiError::AlreadyInitialised)?;
    if got < Threading::Funneled {
        return Err(MpiError::Threading { got });
    }
    let world = universe.world();
    Ok(Mpi {
        rank: world.rank() as usize,
        size: world.size() as usize,
        _universe: universe,
        thread: std::thread::current().id(),
    })
}

impl Mpi {
    /// This process' rank, 0 to `size() - 1`.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// The number of ranks of the job.
    pub fn size(&self) -> usize {
        self.size
    }

    /// Whether this is rank 0, the one that writes.
    pub fn is_root(&self) -> bool {
        self.rank == 0
    }

    /// An evaluator over every rank of the job, each scoring its block on
    /// a local rayon pool of `threads` threads (`None`: rayon's global
    /// pool, as many threads as cores or `RAYON_NUM_THREADS`).
    ///
    /// # Errors
    ///
    /// As [`RayonEvaluator::with_threads`] for `threads` of 0.
    pub fn evaluator(&self, threads: Option<usize>) -> Result<MpiEvaluator> {
        let local = match threads {
            Some(t) => RayonEvaluator::with_threads(t)?,
            None => RayonEvaluator::global(),
        };
        Ok(MpiEvaluator {
            local,
            rank: self.rank,
            size: self.size,
            thread: self.thread,
            comm: Mutex::new(CommStats::default()),
        })
    }

    /// Every rank's outcome of a step that each ran on its own, made one:
    /// `Ok` on every rank when it was `Ok` on every rank, else on every
    /// rank the error of the lowest rank that failed. A collective: every
    /// rank calls it at the same point.
    ///
    /// # Errors
    ///
    /// That [`RankError`].
    pub fn agree(
        &self,
        outcome: std::result::Result<(), String>,
    ) -> std::result::Result<(), RankError> {
        let world = SimpleCommunicator::world();
        let mine = match outcome {
            Ok(()) => vec![0u8],
            Err(m) => status_err(&m),
        };
        let blocks = all_gather_bytes(&world, &mine, self.size).0;
        for (rank, b) in blocks.iter().enumerate() {
            if let Some(m) = err_of(b) {
                return Err(RankError {
                    rank,
                    size: self.size,
                    message: m,
                });
            }
        }
        Ok(())
    }

    /// Waits until every rank is here.
    pub fn barrier(&self) {
        SimpleCommunicator::world().barrier();
    }
}

/// The members (or episodes) rank `rank` of `size` takes of `n`: contiguous
/// blocks in rank order, the first `n % size` ranks one more.
///
/// # Examples
///
/// ```
/// use caaps_mpi::block;
/// assert_eq!([0, 1, 2].map(|r| block(10, r, 3)), [0..4, 4..7, 7..10]);
/// assert_eq!([0, 1, 2].map(|r| block(2, r, 3)), [0..1, 1..2, 2..2]);
/// ```
pub fn block(n: usize, rank: usize, size: usize) -> Range<usize> {
    let size = size.max(1);
    let (q, r) = (n / size, n % size);
    let lo = rank * q + rank.min(r);
    lo..lo + q + usize::from(rank < r)
}

/// What the evaluations of an [`MpiEvaluator`] communicated so far, as
/// seen from this rank.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CommStats {
    /// Collective steps (one per population, block of episodes or block
    /// of items: the hybrid takes two a generation).
    pub calls: u64,
    /// Bytes of the broadcasts (population, seeds, header), as received
    /// (or sent, on rank 0).
    pub broadcast_bytes: u64,
    /// Bytes of every rank's gathered results, as received here.
    pub gather_bytes: u64,
    /// Seconds in the broadcasts.
    pub broadcast_seconds: f64,
    /// Seconds in the gathers, including the wait for the slowest rank.
    pub gather_seconds: f64,
    /// Seconds of this rank's own share of the work.
    pub local_seconds: f64,
}

/// Scores populations, runs evaluation episodes and gathers blocks of
/// items ([`Evaluator::gather`]: the hybrid trainer's population work)
/// over every rank of an MPI job (see the crate docs); the same numbers as
/// [`RayonEvaluator`].
///
/// # Examples
///
/// Any work of independent items, typed, over the ranks (run alone or
/// under `mpirun -np N`, with the same output):
///
/// ```no_run
/// use caaps_core::{RayonEvaluator, gather_on};
/// let mpi = caaps_mpi::init()?;
/// let ev = mpi.evaluator(Some(1))?;
/// // each rank computes its block of the 10 items; every rank gets all 10
/// let run = |r: std::ops::Range<usize>| Ok(r.map(|i| (i, vec![(i as f64).sqrt(); i])).collect());
/// assert_eq!(gather_on(&ev, 10, &run)?, gather_on(&RayonEvaluator::global(), 10, &run)?);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct MpiEvaluator {
    local: RayonEvaluator,
    rank: usize,
    size: usize,
    thread: ThreadId,
    comm: Mutex<CommStats>,
}

impl MpiEvaluator {
    /// This process' rank.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// The number of ranks.
    pub fn size(&self) -> usize {
        self.size
    }

    /// What was communicated so far.
    pub fn comm_stats(&self) -> CommStats {
        *self.comm.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Refuses a call from another thread than [`init`]'s.
    fn check_thread(&self) -> Result<()> {
        if std::thread::current().id() != self.thread {
            return Err(CoreError::External(
                "MpiEvaluator used from another thread than the one that called caaps_mpi::init (MPI is funneled through that thread)".into(),
            ));
        }
        Ok(())
    }

    fn record(&self, f: impl FnOnce(&mut CommStats)) {
        f(&mut self.comm.lock().unwrap_or_else(|e| e.into_inner()));
    }

    /// The gathered blocks made one answer: every block's payload in rank
    /// order, or the lowest failing rank's error (this rank's own error
    /// unchanged, when it is that rank).
    fn collect(&self, blocks: Vec<Vec<u8>>, own: Option<CoreError>) -> Result<Vec<Vec<u8>>> {
        let mut out = Vec::with_capacity(blocks.len());
        for (rank, b) in blocks.into_iter().enumerate() {
            if let Some(message) = err_of(&b) {
                if rank == self.rank
                    && let Some(e) = own
                {
                    return Err(e);
                }
                return Err(CoreError::External(Box::new(RankError {
                    rank,
                    size: self.size,
                    message,
                })));
            }
            out.push(b[1..].to_vec());
        }
        Ok(out)
    }
}

impl Evaluator for MpiEvaluator {
    fn evaluate(
        &self,
        objective: &dyn Objective,
        population: &[Vec<f64>],
        seeds: &[u64],
    ) -> Result<Vec<f64>> {
        self.check_thread()?;
        let world = SimpleCommunicator::world();
        let root = world.process_at_rank(0);
        let t = Instant::now();
        // The header: members, parameters per member, seeds.
        let dim = population.first().map_or(0, Vec::len);
        let mut head = [population.len() as u64, dim as u64, seeds.len() as u64];
        root.broadcast_into(&mut head[..]);
        let (n, d, ns) = (head[0] as usize, head[1] as usize, head[2] as usize);
        let mut flat: Vec<f64> = vec![0.0; n * d];
        let mut seed_buf: Vec<u64> = vec![0; ns];
        // Rank 0's own arguments may be malformed (members of unequal
        // length): what it sends is then padded, and its status says so.
        let mut malformed = None;
        if self.rank == 0 {
            if population.iter().any(|p| p.len() != d) {
                malformed = Some(CoreError::Dimension {
                    what: "population member (members of unequal length)".into(),
                    expected: d,
                    got: population
                        .iter()
                        .map(Vec::len)
                        .find(|l| *l != d)
                        .unwrap_or(d),
                });
            }
            for (dst, p) in flat.chunks_mut(d.max(1)).zip(population) {
                let k = p.len().min(d);
                dst[..k].copy_from_slice(&p[..k]);
            }
            seed_buf.copy_from_slice(seeds);
        }
        root.broadcast_into(&mut flat[..]);
        root.broadcast_into(&mut seed_buf[..]);
        let bcast = t.elapsed().as_secs_f64();
        let pop: Vec<Vec<f64>> = if d == 0 {
            vec![Vec::new(); n]
        } else {
            flat.chunks(d).map(<[f64]>::to_vec).collect()
        };
        let t = Instant::now();
        let result = if let Some(e) = malformed {
            Err(e)
        } else if self.rank != 0 && (pop.as_slice() != population || seed_buf != seeds) {
            Err(CoreError::External(
                format!(
                    "rank {}'s population ({} members, {} seeds) differs from rank 0's ({n} members, {ns} seeds): the ranks do not run the same program",
                    self.rank,
                    population.len(),
                    seeds.len()
                )
                .into(),
            ))
        } else if ns != n {
            Err(CoreError::Dimension {
                what: "seeds for the population".into(),
                expected: n,
                got: ns,
            })
        } else {
            let r = block(n, self.rank, self.size);
            self.local
                .evaluate(objective, &pop[r.clone()], &seed_buf[r])
        };
        let local = t.elapsed().as_secs_f64();
        let sent = Sent {
            bytes: (8 * (3 + n * d + ns)) as u64,
            seconds: bcast,
        };
        let mine = result.map(|fit| {
            let mut b = Vec::with_capacity(8 * fit.len());
            for f in fit {
                f.encode(&mut b);
            }
            b
        });
        let parts = self.exchange(&world, mine, sent, local)?;
        let mut out = Vec::with_capacity(n);
        for p in parts {
            out.extend(
                p.chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))),
            );
        }
        if out.len() != n {
            return Err(CoreError::Dimension {
                what: "fitnesses gathered from the ranks".into(),
                expected: n,
                got: out.len(),
            });
        }
        Ok(out)
    }

    /// The number of ranks times the threads of this rank's pool.
    fn workers(&self) -> usize {
        self.size * self.local.workers()
    }

    /// The episodes as [`Evaluator::gather`]'s items (each encoded by
    /// [`Wire`]): contiguous blocks over the ranks, gathered in order.
    fn episodes(&self, n: usize, run: &EpisodeBlock<'_>) -> Result<Vec<EpisodeStats>> {
        let eps = gather_on(self, n, &|r: Range<usize>| {
            let eps = run(r.clone())?;
            check_block(r, &eps)?;
            Ok(eps)
        })?;
        check_block(0..n, &eps)?;
        Ok(eps)
    }

    /// Rank `k` computes the items [`block`]`(n, k, size)` on its local
    /// pool; every rank's items are gathered on every rank, in order.
    fn gather(&self, n: usize, run: &ItemBlock<'_>) -> Result<Vec<Vec<u8>>> {
        self.check_thread()?;
        let world = SimpleCommunicator::world();
        let t = Instant::now();
        let mut head = [n as u64];
        world.process_at_rank(0).broadcast_into(&mut head[..]);
        let sent = Sent {
            bytes: 8,
            seconds: t.elapsed().as_secs_f64(),
        };
        let t = Instant::now();
        let r = block(n, self.rank, self.size);
        let result = if head[0] as usize != n {
            Err(CoreError::External(
                format!(
                    "rank {} gathers {n} items, rank 0 {}: the ranks do not run the same program",
                    self.rank, head[0]
                )
                .into(),
            ))
        } else {
            self.local
                .gather(r.len(), &|sub: Range<usize>| {
                    run(r.start + sub.start..r.start + sub.end)
                })
                .and_then(|items| check_items(r.clone(), items.len()).map(|()| items))
        };
        let local = t.elapsed().as_secs_f64();
        let mine = result.map(|items| encode_items(&items));
        let parts = self.exchange(&world, mine, sent, local)?;
        let mut out = Vec::with_capacity(n);
        for (rank, p) in parts.iter().enumerate() {
            out.extend(decode_items(p).map_err(|e| {
                CoreError::External(
                    format!("rank {rank} sent a malformed block of items: {e}").into(),
                )
            })?);
        }
        check_items(0..n, out.len())?;
        Ok(out)
    }
}

/// What a collective step broadcast before the ranks' work.
struct Sent {
    /// Bytes.
    bytes: u64,
    /// Seconds.
    seconds: f64,
}

impl MpiEvaluator {
    /// The end of every collective step: this rank's outcome (its
    /// payload, or its error) with a status byte, gathered from every rank
    /// on every rank (`MPI_Allgatherv`), the step's communication recorded
    /// with what was `sent` before and the `local` seconds of this rank's
    /// share; every rank's payload in rank order, or on every rank the
    /// lowest failing rank's error ([`MpiEvaluator::collect`]).
    fn exchange(
        &self,
        world: &SimpleCommunicator,
        outcome: Result<Vec<u8>>,
        sent: Sent,
        local: f64,
    ) -> Result<Vec<Vec<u8>>> {
        let (mine, own) = match outcome {
            Ok(payload) => {
                let mut b = Vec::with_capacity(1 + payload.len());
                b.push(0u8);
                b.extend_from_slice(&payload);
                (b, None)
            }
            Err(e) => (status_err(&e.to_string()), Some(e)),
        };
        let t = Instant::now();
        let (blocks, gathered) = all_gather_bytes(world, &mine, self.size);
        let gather = t.elapsed().as_secs_f64();
        self.record(|c| {
            c.calls += 1;
            c.broadcast_bytes += sent.bytes;
            c.gather_bytes += gathered as u64;
            c.broadcast_seconds += sent.seconds;
            c.gather_seconds += gather;
            c.local_seconds += local;
        });
        self.collect(blocks, own)
    }
}

/// The status block of an error: 1, then the message.
fn status_err(message: &str) -> Vec<u8> {
    let mut b = vec![1u8];
    b.extend_from_slice(message.as_bytes());
    b
}

/// The message of an error block, `None` for an `Ok` one.
fn err_of(block: &[u8]) -> Option<String> {
    match block.first() {
        Some(0) => None,
        Some(_) => Some(String::from_utf8_lossy(&block[1..]).into_owned()),
        None => Some("an empty status block".into()),
    }
}

/// A block of items as one payload: each item's length, then its bytes.
fn encode_items(items: &[Vec<u8>]) -> Vec<u8> {
    let mut b = Vec::with_capacity(items.iter().map(|i| 8 + i.len()).sum());
    for i in items {
        i.len().encode(&mut b);
        b.extend_from_slice(i);
    }
    b
}

/// The items of an [`encode_items`] payload.
fn decode_items(payload: &[u8]) -> Result<Vec<Vec<u8>>> {
    let mut rd = WireReader::new(payload);
    let mut out = Vec::new();
    while rd.remaining() > 0 {
        let len = usize::decode(&mut rd)?;
        out.push(rd.take(len)?.to_vec());
    }
    Ok(out)
}

/// Every rank's `mine`, in rank order, and the bytes received.
fn all_gather_bytes(world: &SimpleCommunicator, mine: &[u8], size: usize) -> (Vec<Vec<u8>>, usize) {
    let mut lens = vec![0u64; size];
    world.all_gather_into(&(mine.len() as u64), &mut lens[..]);
    let counts: Vec<mpi::Count> = lens.iter().map(|l| *l as mpi::Count).collect();
    let displs: Vec<mpi::Count> = counts
        .iter()
        .scan(0, |acc, c| {
            let d = *acc;
            *acc += c;
            Some(d)
        })
        .collect();
    let total: usize = lens.iter().map(|l| *l as usize).sum();
    let mut all = vec![0u8; total];
    {
        let mut part = PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
        world.all_gather_varcount_into(mine, &mut part);
    }
    let blocks = counts
        .iter()
        .zip(&displs)
        .map(|(c, d)| all[*d as usize..(*d + *c) as usize].to_vec())
        .collect();
    (blocks, total + 8 * size)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_cover_every_member_once() {
        for n in 0..20 {
            for size in 1..6 {
                let all: Vec<usize> = (0..size).flat_map(|r| block(n, r, size)).collect();
                assert_eq!(all, (0..n).collect::<Vec<_>>(), "n {n} size {size}");
                let lens: Vec<usize> = (0..size).map(|r| block(n, r, size).len()).collect();
                assert!(lens.iter().max().unwrap() - lens.iter().min().unwrap() <= 1);
            }
        }
    }

    #[test]
    fn item_blocks_round_trip_to_the_bit() {
        use caaps_core::wire::{from_bytes, to_bytes};
        // items as the hybrid sends them: awkward floats, empty items
        let floats = vec![
            0.1 + 0.2,
            -0.0,
            f64::MIN_POSITIVE / 3.0,
            f64::from_bits(0x7ff8_0000_0000_0001),
        ];
        let items = vec![
            to_bytes(&floats),
            Vec::new(),
            to_bytes(&(7usize, vec![1.5f32])),
        ];
        let payload = encode_items(&items);
        assert_eq!(
            payload.len(),
            3 * 8 + items.iter().map(Vec::len).sum::<usize>()
        );
        let back = decode_items(&payload).unwrap();
        assert_eq!(back, items);
        let f: Vec<f64> = from_bytes(&back[0]).unwrap();
        assert_eq!(
            f.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            floats.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(decode_items(&[]).unwrap(), Vec::<Vec<u8>>::new());
        // cut anywhere inside a record: refused, never a short item
        for cut in [1, 7, 9, payload.len() - 1] {
            assert!(decode_items(&payload[..cut]).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn status_blocks() {
        assert_eq!(err_of(&[0, 1, 2]), None);
        assert_eq!(err_of(&status_err("boom")).as_deref(), Some("boom"));
        assert!(err_of(&[]).is_some());
        let e = RankError {
            rank: 2,
            size: 3,
            message: "reset failed".into(),
        };
        assert_eq!(e.to_string(), "MPI rank 2 of 3: reset failed");
    }
}
