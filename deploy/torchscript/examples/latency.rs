//! p50/p99 of one (1, 50, 8) forward on one thread for each TorchScript file given: window
//! modules (B, 50, 8) -> (B, 50, 8) first, then, after `--rows`, row modules (B, 50, 8) -> (B, 8);
//! 2 000 timed forwards each after 200 warm-up, in ten rounds interleaved across the files.
//! `cargo run --release -p dyad-torchscript --example latency -- MODEL.pt... [--rows ROW_MODEL.pt...]`

use dyad_torchscript::{Model, Window};

fn main() {
    tch::set_num_threads(1);
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().all(|a| a == "--rows") {
        eprintln!("usage: latency MODEL.pt... [--rows ROW_MODEL.pt...]");
        std::process::exit(2);
    }
    let input = Window::new((0..400).map(|i| ((i as f32) * 0.01).sin()).collect()).expect("one window");
    let mut models: Vec<(String, Model, bool)> = vec![];
    let mut rows = false;
    for p in args {
        if p == "--rows" {
            rows = true;
            continue;
        }
        let model = Model::load(std::path::Path::new(&p)).unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(1)
        });
        models.push((p, model, rows));
    }
    let run = |model: &Model, rows: bool| {
        let ok = if rows {
            model.forward_row(&input).map(|_| ())
        } else {
            model.forward(&input).map(|_| ())
        };
        if let Err(e) = ok {
            eprintln!("{e}");
            std::process::exit(1)
        }
    };
    for (_, model, rows) in &models {
        for _ in 0..200 {
            run(model, *rows);
        }
    }
    // Ten interleaved rounds of 200 forwards per model, so that every model sees the same
    // background load (on a shared machine it changes within seconds).
    let mut ms = vec![Vec::with_capacity(2000); models.len()];
    for _ in 0..10 {
        for ((_, model, rows), ms) in models.iter().zip(&mut ms) {
            for _ in 0..200 {
                let t = std::time::Instant::now();
                run(model, *rows);
                ms.push(t.elapsed().as_secs_f64() * 1000.0);
            }
        }
    }
    for ((p, _, _), ms) in models.iter().zip(&mut ms) {
        ms.sort_by(f64::total_cmp);
        println!("rust   {p}: p50 {:.3} ms, p99 {:.3} ms", ms[1000], ms[1980]);
    }
}
