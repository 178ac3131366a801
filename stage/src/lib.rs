//! What every pipeline stage shares with the runner: the folders a stage reads and writes
//! ([`Folders`]) and the [`Sink`] its metrics and progress go to. A stage is a function in its
//! own crate, `fn(&Valid<Params>, &Folders, &mut dyn Sink) -> Result<_, CrateError>`; the binary
//! (`dyad job`) turns a job spec into those arguments and the sink into stdout lines, and may
//! hand the stage the [`Threads`] its runner grants as it runs.

mod folders;
mod line;
mod sink;
mod threads;

pub use folders::{Folders, MissingInput};
pub use line::{Metric, Progress};
pub use sink::{Collected, JsonLines, Shared, Sink, ToRunner};
pub use threads::{Threads, GRANTS_ON_STDIN};
