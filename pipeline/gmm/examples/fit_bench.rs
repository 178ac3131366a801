//! Times `dyad_gmm::fit` for scripts/bench-gmm, on data that bench/gmm_vs_sklearn.py also fits.
//!
//! fit_bench write DATA.csv N     writes N seeded synthetic 4-D points
//! fit_bench time DATA.csv K REPEATS  fits REPEATS times, prints one JSON line
//! fit_bench init DATA.csv K REPEATS  times only the k-means that starts EM (src/init.rs)

#[path = "../tests/common/synthetic.rs"]
#[allow(dead_code)]
mod synthetic;

use std::time::Instant;

use dyad_gmm::{fit, GmmParams};
use linfa::traits::Fit;
use linfa::DatasetBase;
use linfa_clustering::KMeans;
use rand_xoshiro::rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256Plus;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["write", path, n] => {
            let data = synthetic::truth().sample(n.parse().expect("N"), 12);
            let lines: Vec<String> = data
                .iter()
                .map(|r| r.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(","))
                .collect();
            std::fs::write(path, lines.join("\n") + "\n").expect("write the CSV");
        }
        ["time", path, k, repeats] => {
            let data = read_csv(path);
            let params = GmmParams {
                components: k.parse().expect("K"),
                ..GmmParams::default()
            }
            .validate()
            .unwrap();
            let mut mixture = None;
            let seconds = timed(repeats, || mixture = Some(fit(&data, &params).expect("fit")));
            let ll = mixture.expect("REPEATS >= 1").mean_log_likelihood(&data);
            println!("{{\"seconds\": {seconds:?}, \"mean_log_likelihood\": {ll:?}}}");
        }
        ["init", path, k, repeats] => {
            let data = read_csv(path);
            let records =
                ndarray::Array2::from_shape_vec((data.len(), data[0].len()), data.concat()).unwrap();
            let dataset = DatasetBase::from(records);
            let p = GmmParams::default();
            // What src/init.rs runs (private, so repeated here): linfa's KMeans, `kmeans_runs`
            // k-means++ runs, linfa's 300 iterations and tolerance 1e-4.
            let seconds = timed(repeats, || {
                KMeans::params_with_rng(k.parse().expect("K"), Xoshiro256Plus::seed_from_u64(p.seed))
                    .n_runs(p.kmeans_runs as usize)
                    .max_n_iterations(300)
                    .tolerance(1e-4)
                    .fit(&dataset)
                    .expect("k-means");
            });
            println!("{{\"seconds\": {seconds:?}}}");
        }
        _ => {
            eprintln!("usage: fit_bench write DATA.csv N | fit_bench (time|init) DATA.csv K REPEATS");
            std::process::exit(2);
        }
    }
}

fn read_csv(path: &str) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).expect("read the CSV");
    text.lines()
        .map(|l| l.split(',').map(|v| v.parse().expect("a number")).collect())
        .collect()
}

/// Wall seconds of each of REPEATS calls of `f`.
fn timed(repeats: &str, mut f: impl FnMut()) -> Vec<f64> {
    (0..repeats.parse::<usize>().expect("REPEATS"))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect()
}
