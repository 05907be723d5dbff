//! The threads the contact loop and the integration run on.
//!
//! The loops split their work into chunks that do not depend on the number of threads and
//! write disjoint outputs, so a run gives bit-identical results on any number of threads; the
//! threads only change how fast the chunks are done.

use std::sync::Arc;

/// A pool of worker threads (none for one thread) and the aggregate size from which it is
/// used.
#[derive(Clone)]
pub(crate) struct Workers {
    pool: Option<Arc<rayon::ThreadPool>>,
    threads: usize,
    min_particles: usize,
}

impl std::fmt::Debug for Workers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Workers")
            .field("threads", &self.threads)
            .field("min_particles", &self.min_particles)
            .finish()
    }
}

impl Default for Workers {
    /// [`Workers::single`].
    fn default() -> Self {
        Self::single()
    }
}

impl Workers {
    /// Everything on the calling thread.
    pub(crate) fn single() -> Self {
        Self {
            pool: None,
            threads: 1,
            min_particles: usize::MAX,
        }
    }

    /// `threads` threads for aggregates of at least `min_particles` particles. If the
    /// operating system refuses the threads, everything runs on the calling thread, which
    /// gives the same results.
    pub(crate) fn new(threads: usize, min_particles: usize) -> Self {
        if threads <= 1 {
            return Self::single();
        }
        match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
            Ok(pool) => Self {
                pool: Some(Arc::new(pool)),
                threads,
                min_particles,
            },
            Err(_) => Self::single(),
        }
    }

    /// Threads used for an aggregate of `particles` particles.
    pub(crate) fn threads_for(&self, particles: usize) -> usize {
        if self.pool.is_some() && particles >= self.min_particles {
            self.threads
        } else {
            1
        }
    }

    /// Runs `f` inside the pool (rayon's parallel iterators in `f` use its threads).
    pub(crate) fn run<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            Some(pool) => pool.install(f),
            None => f(),
        }
    }
}
