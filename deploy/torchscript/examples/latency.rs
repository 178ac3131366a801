//! p50/p99 of one (1, 50, 8) forward on one thread for each model given: TorchScript window
//! modules (B, 50, 8) -> (B, 50, 8) first, then, after `--rows`, row modules (B, 50, 8) -> (B, 8),
//! and for each `--native SOURCE` the native kernel (`dyad-kernel`) on the whole window and on
//! row `--row R` (default 25). SOURCE is a bundle folder (its `native.weights`, checked against
//! its golden.json) or a TorchScript file in the authors' layout (checked against the golden.json
//! beside it). 2 000 timed forwards each after 200 warm-up, in ten rounds interleaved across all.
//! `cargo run --release -p dyad-torchscript --example latency -- MODEL.pt... [--rows ROW_MODEL.pt...] [--row R] [--native SOURCE]...`

use dyad_kernel::NativeLstm;
use dyad_torchscript::{authors_weights, read_weights, GoldenFile, Model, Window};
use std::path::{Path, PathBuf};

enum Job {
    Window(Model),
    Row(Model),
    NativeWindow(NativeLstm),
    NativeRow(NativeLstm, usize),
}

fn die(message: impl std::fmt::Display) -> ! {
    eprintln!("{message}");
    std::process::exit(1)
}

/// The kernel on SOURCE's weights, after it reproduced SOURCE's golden outputs within the
/// golden bound (`dyad_tolerance::LSTM_OUTPUT`).
fn native(source: &Path) -> NativeLstm {
    let (weights, golden, entry) = if source.is_dir() {
        let manifest =
            dyad_bundle::Manifest::read(&source.join(dyad_bundle::MANIFEST_FILE)).unwrap_or_else(|e| die(e));
        let file = manifest
            .native
            .map(|n| n.weights)
            .unwrap_or_else(|| die(format!("{}: no native.weights in the manifest", source.display())));
        (source.join(file), source.join(manifest.golden), manifest.module)
    } else {
        let name = source
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        (source.to_path_buf(), source.with_file_name("golden.json"), name)
    };
    let w = if weights.extension().is_some_and(|e| e == "pt") {
        authors_weights(&Model::load(&weights).unwrap_or_else(|e| die(e)))
    } else {
        read_weights(&weights)
    }
    .unwrap_or_else(|e| die(e));
    let mut kernel = NativeLstm::new(&w).unwrap_or_else(|e| die(e));
    let v = GoldenFile::read(&golden)
        .and_then(|g| g.verify_native(&mut kernel, &entry, &weights, dyad_tolerance::LSTM_OUTPUT))
        .unwrap_or_else(|e| die(e));
    if !v.passed() {
        die(format!(
            "{}: max |diff| {} from {}",
            weights.display(),
            v.max_abs_diff,
            golden.display()
        ));
    }
    eprintln!(
        "native {} ({}): golden max |diff| {:.1e}",
        source.display(),
        kernel.isa().name(),
        v.max_abs_diff
    );
    kernel
}

fn main() {
    tch::set_num_threads(1);
    let mut args = std::env::args().skip(1);
    let input = Window::new((0..400).map(|i| ((i as f32) * 0.01).sin()).collect()).expect("one window");
    let (mut jobs, mut rows, mut row, mut natives) =
        (Vec::<(String, Job)>::new(), false, 25usize, Vec::<PathBuf>::new());
    while let Some(a) = args.next() {
        match a.as_str() {
            "--rows" => rows = true,
            "--row" => {
                row = args
                    .next()
                    .and_then(|r| r.parse().ok())
                    .unwrap_or_else(|| die("--row takes 0..=49"))
            }
            "--native" => natives.push(
                args.next()
                    .unwrap_or_else(|| die("--native takes a bundle folder or an authors' .pt"))
                    .into(),
            ),
            p => {
                let model = Model::load(Path::new(p)).unwrap_or_else(|e| die(e));
                jobs.push((
                    p.to_string(),
                    if rows { Job::Row(model) } else { Job::Window(model) },
                ));
            }
        }
    }
    for source in natives {
        let k = native(&source);
        jobs.push((
            format!("native {} window", source.display()),
            Job::NativeWindow(k),
        ));
        jobs.push((
            format!("native {} row {row}", source.display()),
            Job::NativeRow(native(&source), row),
        ));
    }
    if jobs.is_empty() {
        die("usage: latency MODEL.pt... [--rows ROW_MODEL.pt...] [--row R] [--native SOURCE]...");
    }
    let mut out = [0.0f32; 8];
    let mut run = |job: &mut Job| {
        let ok = match job {
            Job::Window(m) => m.forward(&input).map(|_| ()).map_err(|e| e.to_string()),
            Job::Row(m) => m.forward_row(&input).map(|_| ()).map_err(|e| e.to_string()),
            Job::NativeWindow(k) => k.forward(&input.values).map(|_| ()).map_err(|e| e.to_string()),
            Job::NativeRow(k, r) => k.row_into(&input.values, *r, &mut out).map_err(|e| e.to_string()),
        };
        if let Err(e) = ok {
            die(e)
        }
    };
    for (_, job) in &mut jobs {
        for _ in 0..200 {
            run(job);
        }
    }
    // Ten interleaved rounds of 200 forwards per model, so that every model sees the same
    // background load (on a shared machine it changes within seconds).
    let mut ms = vec![Vec::with_capacity(2000); jobs.len()];
    for _ in 0..10 {
        for ((_, job), ms) in jobs.iter_mut().zip(&mut ms) {
            for _ in 0..200 {
                let t = std::time::Instant::now();
                run(job);
                ms.push(t.elapsed().as_secs_f64() * 1000.0);
            }
        }
    }
    for ((p, _), ms) in jobs.iter().zip(&mut ms) {
        ms.sort_by(f64::total_cmp);
        println!("rust   {p}: p50 {:.3} ms, p99 {:.3} ms", ms[1000], ms[1980]);
    }
}
