//! A fold killed with SIGKILL anywhere — after some batches of an epoch, after an epoch's
//! validation but before its checkpoint, right after a checkpoint, after the last one, and at
//! seeded random moments — and started again each time ends with the weights, history and
//! best epoch of an uninterrupted run, bit for bit (issue 19.2), with either engine (the
//! native one's weights and Adam state go through the same checkpoint).
//!
//! Every training runs in a child process (this test binary again, with `CHILD` set): a real
//! kill, and torch's global random generator is never shared with another test's thread.

use dyad_lstm::{train, Engine, LstmParams, Progress, Schedule, TrainedLstm, CHECKPOINT_FILE};
use dyad_windows::{WindowParams, WindowSet};
use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};
use std::io::Write;
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TEST: &str = "a_fold_killed_anywhere_ends_bit_for_bit_where_an_uninterrupted_one_ends";
/// `<folder>|<kill point>|<engine>`: run as the child that trains into `<folder>`.
const CHILD: &str = "DYAD_LSTM_KILL_CHILD";
const EPOCHS: usize = 3;

/// Where a child kills itself; `None`: it trains to the end and saves the model.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kill {
    Batch(usize, usize),
    Epoch(usize),
    Checkpointed(usize),
    None,
}

impl Kill {
    fn encode(self) -> String {
        match self {
            Kill::Batch(e, b) => format!("batch:{e}:{b}"),
            Kill::Epoch(e) => format!("epoch:{e}"),
            Kill::Checkpointed(e) => format!("checkpointed:{e}"),
            Kill::None => "none".into(),
        }
    }

    fn decode(s: &str) -> Kill {
        let n: Vec<usize> = s.split(':').skip(1).map(|v| v.parse().unwrap()).collect();
        match s.split(':').next().unwrap() {
            "batch" => Kill::Batch(n[0], n[1]),
            "epoch" => Kill::Epoch(n[0]),
            "checkpointed" => Kill::Checkpointed(n[0]),
            _ => Kill::None,
        }
    }
}

/// A delayed copy of the input as the target (enough to learn something in three epochs).
fn windows() -> WindowSet {
    let rows = 700;
    let f = |c: usize, r: i64| ((r as f64) * (0.03 + 0.005 * c as f64)).sin() as f32;
    let mut series = Vec::with_capacity(rows * 16);
    for r in 0..rows as i64 {
        series.extend((0..8).map(|c| f(c, r)));
        series.extend((0..8).map(|c| f(c, r - 4)));
    }
    let params = WindowParams {
        shift: 2,
        ..WindowParams::default()
    };
    WindowSet::single_segment(params, 333.0, series)
}

fn params(engine: Engine) -> dyad_lstm::ValidLstmParams {
    LstmParams {
        epochs: EPOCHS,
        batch_size: 32,
        learning_rate: 3e-3,
        seed: 5,
        patience: 0,
        schedule: Schedule::Cosine,
        normalise: true,
        device: "cpu".into(),
        engine,
        identity: false,
    }
    .validate()
    .unwrap()
}

fn engine_name(engine: Engine) -> &'static str {
    match engine {
        Engine::Native => "native",
        Engine::Libtorch => "libtorch",
    }
}

/// The child: trains into `dir/scratch`, logs where each attempt started, and dies at `kill`.
fn child(dir: &Path, kill: Kill, engine: Engine) {
    tch::set_num_threads(1);
    let set = windows();
    let (tr, va): (Vec<usize>, Vec<usize>) = (0..set.len()).partition(|i| i % 4 != 0);
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join("started.log"))
        .unwrap();
    let die = || -> ! {
        // SIGKILL: no unwinding, no destructors, no flushing; what is on disk is what stays.
        unsafe { libc::kill(libc::getpid(), libc::SIGKILL) };
        unreachable!("SIGKILL returned");
    };
    let m = train(
        &set,
        &tr,
        &va,
        &params(engine),
        Some(&dir.join("scratch")),
        None,
        &mut |p| match p {
            Progress::Started {
                resumed_after,
                ignored,
            } => {
                writeln!(log, "{resumed_after} {}", ignored.is_some()).unwrap();
            }
            Progress::Batch { epoch, batch, .. } if kill == Kill::Batch(epoch, batch) => die(),
            Progress::Epoch(e) if kill == Kill::Epoch(e.epoch) => die(),
            Progress::Checkpointed { epoch } if kill == Kill::Checkpointed(epoch) => die(),
            _ => {}
        },
    )
    .unwrap();
    std::fs::create_dir_all(dir.join("out")).unwrap();
    m.save(&dir.join("out")).unwrap();
}

fn spawn(dir: &Path, kill: Kill, engine: Engine) -> Command {
    let mut c = Command::new(std::env::current_exe().unwrap());
    let spec = format!("{}|{}|{}", dir.display(), kill.encode(), engine_name(engine));
    c.args(["--exact", TEST, "--nocapture", "--test-threads=1"])
        .env(CHILD, spec)
        .stdout(Stdio::null());
    c
}

/// Runs a child to its end (`Kill::None`) or to its kill.
fn run(dir: &Path, kill: Kill, engine: Engine) {
    let out = spawn(dir, kill, engine).stderr(Stdio::piped()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    match kill {
        Kill::None => assert!(out.status.success(), "{kill:?}: {:?}\n{err}", out.status),
        _ => assert_eq!(
            out.status.signal(),
            Some(libc::SIGKILL),
            "{kill:?}: {:?}\n{err}",
            out.status
        ),
    }
}

fn started(dir: &Path) -> Vec<String> {
    let log = std::fs::read_to_string(dir.join("started.log")).unwrap();
    log.lines().map(String::from).collect()
}

/// The model a child saved: every value's bits equal to the reference's, and the same
/// history (seconds aside) and best epoch.
fn assert_same_model(reference: &Path, other: &Path, what: &str) {
    let read = |d: &Path| {
        let mut t = tch::Tensor::read_safetensors(d.join("out/model.safetensors")).unwrap();
        t.sort_by(|a, b| a.0.cmp(&b.0));
        t
    };
    let (a, b) = (read(reference), read(other));
    assert_eq!(a.len(), b.len(), "{what}");
    for ((na, ta), (nb, tb)) in a.iter().zip(&b) {
        assert_eq!(na, nb, "{what}");
        let bits = |t: &tch::Tensor| -> Vec<u32> {
            let v = Vec::<f32>::try_from(t.flatten(0, -1)).unwrap();
            v.into_iter().map(f32::to_bits).collect()
        };
        let (ba, bb) = (bits(ta), bits(tb));
        let differ = ba.iter().zip(&bb).filter(|(x, y)| x != y).count();
        assert_eq!(
            differ,
            0,
            "{what}: {differ} of {} values of {na} differ",
            ba.len()
        );
    }
    let (ma, mb) = (
        TrainedLstm::load(&reference.join("out")).unwrap(),
        TrainedLstm::load(&other.join("out")).unwrap(),
    );
    let losses = |m: &TrainedLstm| {
        m.meta
            .history
            .iter()
            .map(|e| {
                (
                    e.epoch,
                    e.learning_rate.to_bits(),
                    e.train_loss.to_bits(),
                    e.validation_loss.to_bits(),
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(losses(&ma), losses(&mb), "{what}: history");
    assert_eq!(
        (
            ma.meta.epochs_run,
            ma.meta.best_epoch,
            ma.meta.best_validation_loss.to_bits()
        ),
        (
            mb.meta.epochs_run,
            mb.meta.best_epoch,
            mb.meta.best_validation_loss.to_bits()
        ),
        "{what}"
    );
}

#[test]
fn a_fold_killed_anywhere_ends_bit_for_bit_where_an_uninterrupted_one_ends() {
    if let Ok(spec) = std::env::var(CHILD) {
        let parts: Vec<&str> = spec.split('|').collect();
        let engine = if parts[2] == "native" {
            Engine::Native
        } else {
            Engine::Libtorch
        };
        return child(Path::new(parts[0]), Kill::decode(parts[1]), engine);
    }
    for engine in [Engine::Native, Engine::Libtorch] {
        killed_anywhere(engine);
    }
}

fn killed_anywhere(engine: Engine) {
    let root = tempfile::tempdir().unwrap();
    let reference = root.path().join("reference");
    std::fs::create_dir_all(&reference).unwrap();
    let t0 = Instant::now();
    run(&reference, Kill::None, engine);
    let uninterrupted = t0.elapsed();
    assert_eq!(started(&reference), ["0 false"]);
    let batches = {
        let set = windows();
        (0..set.len()).filter(|i| i % 4 != 0).count().div_ceil(32)
    };
    assert!(batches >= 4, "{batches} batches an epoch");

    // Every kind of moment, each attempt resuming from what the one before left.
    let killed = root.path().join("killed");
    std::fs::create_dir_all(killed.join("scratch")).unwrap();
    // Left by the previous checkpoint format and by a write killed before its rename: ignored.
    std::fs::write(killed.join("scratch/checkpoint.json"), b"{\"epoch\": 2}").unwrap();
    std::fs::write(killed.join("scratch/last.safetensors"), b"old").unwrap();
    std::fs::write(
        dyad_files::temporary(&killed.join("scratch").join(CHECKPOINT_FILE)),
        b"half",
    )
    .unwrap();
    let kills = [
        Kill::Batch(1, 2),
        Kill::Checkpointed(1),
        Kill::Batch(2, 1),
        Kill::Epoch(2),
        Kill::Checkpointed(2),
        Kill::Batch(3, batches - 1),
        Kill::Epoch(3),
        Kill::Checkpointed(3),
    ];
    for k in kills {
        run(&killed, k, engine);
    }
    run(&killed, Kill::None, engine);
    let resumed: Vec<String> = started(&killed);
    assert_eq!(
        resumed,
        ["0 false", "0 false", "1 false", "1 false", "1 false", "2 false", "2 false", "2 false", "3 false"],
        "where each attempt started"
    );
    assert!(
        !killed.join("scratch/checkpoint.json").exists() && !killed.join("scratch/last.safetensors").exists()
    );
    let what = format!("{engine:?}: killed at every kind of moment");
    assert_same_model(&reference, &killed, &what);

    // A checkpoint cut short (a disk that lost its tail) is not half-loaded: the fold starts
    // over, and still ends where the reference does.
    let cut = root.path().join("cut");
    std::fs::create_dir_all(&cut).unwrap();
    run(&cut, Kill::Checkpointed(1), engine);
    let file = cut.join("scratch").join(CHECKPOINT_FILE);
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    run(&cut, Kill::None, engine);
    assert_eq!(started(&cut), ["0 false", "0 true"]);
    assert_same_model(
        &reference,
        &cut,
        &format!("{engine:?}: resumed from a cut checkpoint"),
    );

    // SIGKILL from outside at seeded moments within an uninterrupted run's time (some land
    // while a checkpoint is written), then a run to the end.
    let random = root.path().join("random");
    std::fs::create_dir_all(&random).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    for _ in 0..4 {
        let mut c = spawn(&random, Kill::None, engine)
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let at = Duration::from_micros(rng.next_u64() % uninterrupted.as_micros() as u64);
        std::thread::sleep(at);
        // It may have finished already; a kill that lands while it saves the model is
        // repaired by the last run, which resumes after the final epoch.
        let _ = c.kill();
        c.wait().unwrap();
    }
    run(&random, Kill::None, engine);
    assert_same_model(
        &reference,
        &random,
        &format!("{engine:?}: killed at seeded moments"),
    );
}
