//! `--threads N`: how many worker threads the frame-parallel commands (`replay`, `calibrate`,
//! `verify`) use. Frames are independent and the results are collected in frame order (the EKF
//! then runs in order), so the output does not depend on `N`; only the wall time does.

use crate::exit::CliError;
use clap::Args;

/// The most worker threads `--threads` accepts.
pub const MAX_THREADS: u16 = 256;

/// The `--threads` option.
#[derive(Debug, Clone, Copy, Default, Args)]
pub struct ThreadsArg {
    /// Worker threads for the frames, 1 to 256 [default: one per CPU]. The results do not depend
    /// on it.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..=i64::from(MAX_THREADS)))]
    pub threads: Option<u16>,
}

impl ThreadsArg {
    /// Runs `work` on a pool of the requested size (every rayon call inside it uses that pool).
    ///
    /// # Errors
    /// A runtime error when the operating system refuses to start the threads.
    pub fn install<T: Send>(&self, work: impl FnOnce() -> T + Send) -> Result<T, CliError> {
        let mut builder = rayon::ThreadPoolBuilder::new();
        if let Some(n) = self.threads {
            builder = builder.num_threads(usize::from(n));
        }
        let pool = builder
            .build()
            .map_err(|e| CliError::runtime(format!("--threads: cannot start the worker threads: {e}")))?;
        Ok(pool.install(work))
    }

    /// The number of threads [`Self::install`] runs on.
    pub fn count(&self) -> usize {
        self.threads.map_or_else(rayon::current_num_threads, usize::from)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn install_uses_the_requested_pool() {
        for n in [1u16, 3] {
            let arg = ThreadsArg { threads: Some(n) };
            assert_eq!(arg.install(rayon::current_num_threads).unwrap(), usize::from(n));
            assert_eq!(arg.count(), usize::from(n));
        }
        let default = ThreadsArg::default();
        assert_eq!(default.install(rayon::current_num_threads).unwrap(), default.count());
    }
}
