//! The Synthetic Therapist's eight single-output LSTMs (8 inputs → 50 hidden, one layer, a
//! linear head at every step) run by a hand-written kernel instead of the TorchScript
//! interpreter.
//!
//! At batch 1 the TorchScript module's cost is per op, not arithmetic: ~13 µs per recurrent
//! step for four small ops. The arithmetic of a step is ~93 k multiply-adds for all eight
//! models, a few µs on one core. This crate does that arithmetic directly, on weights laid out
//! once in the order a step streams them (see `pack.rs`), eight lanes at a time.
//!
//! The kernel is not a new model: it takes the weights of the module it replaces, and its users
//! (the robot node) accept it only after it reproduces that module's golden outputs.

mod error;
use dyad_activations as exp;
mod kernel;
mod pack;
mod scalar;
#[cfg(target_arch = "x86_64")]
mod x86;

pub use dyad_lstm_weights::{LstmWeights, WeightsError, FIELDS, GROUPS, HIDDEN, INPUTS, STEPS};
pub use error::KernelError;
pub use kernel::{Isa, NativeLstm, KERNEL_VAR};
