//! p50/p99 of one (1, 50, 8) forward on one thread for each TorchScript file given.
//! `cargo run --release -p dyad-torchscript --example latency -- MODEL.pt...`

use dyad_torchscript::{Model, Window};

fn main() {
    tch::set_num_threads(1);
    let paths: Vec<String> = std::env::args().skip(1).collect();
    if paths.is_empty() {
        eprintln!("usage: latency MODEL.pt...");
        std::process::exit(2);
    }
    let input = Window::new((0..400).map(|i| ((i as f32) * 0.01).sin()).collect()).expect("one window");
    for p in paths {
        let model = Model::load(std::path::Path::new(&p)).expect("model loads");
        for _ in 0..200 {
            model.forward(&input).expect("forward");
        }
        let mut ms: Vec<f64> = (0..2000)
            .map(|_| {
                let t = std::time::Instant::now();
                model.forward(&input).expect("forward");
                t.elapsed().as_secs_f64() * 1000.0
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        println!("rust   {p}: p50 {:.3} ms, p99 {:.3} ms", ms[1000], ms[1980]);
    }
}
