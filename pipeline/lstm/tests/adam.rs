//! Our Adam (`adam.rs`, whose state a checkpoint can hold) against libtorch's behind
//! `tch::nn::Adam::default()`, which every fold trained with before: the same weights bit for
//! bit after many steps with a changing learning rate, so moving to ours changed no figure.

use dyad_lstm::{Adam, GroupedLstm};
use tch::{nn, nn::OptimizerConfig, Device, Kind, Tensor};

#[test]
fn our_adam_steps_the_grouped_lstm_exactly_as_libtorchs_adam_does() {
    tch::set_num_threads(1);
    let make = || {
        tch::manual_seed(7);
        let vs = nn::VarStore::new(Device::Cpu);
        let lstm = GroupedLstm::new(&vs.root(), 0);
        (vs, lstm)
    };
    let (vs_torch, lstm_torch) = make();
    let (vs_ours, lstm_ours) = make();
    let mut torch = nn::Adam::default().build(&vs_torch, 3e-3).unwrap();
    let mut names: Vec<String> = vs_ours.variables().keys().cloned().collect();
    names.sort();
    let vars = vs_ours.variables();
    let mut ours = Adam::new(names.iter().map(|n| vars[n].shallow_clone()).collect(), 3e-3);
    tch::manual_seed(11);
    let batch = || Tensor::randn([8, 50, 8], (Kind::Float, Device::Cpu));
    for step in 0..40 {
        let (x, y) = (batch(), batch());
        let lr = 3e-3 * 0.5 * (1.0 + (step as f64 * 0.1).cos());
        torch.set_lr(lr);
        ours.set_lr(lr);
        torch.backward_step(&lstm_torch.forward(&x, None).mse_loss(&y, tch::Reduction::Mean));
        ours.backward_step(&lstm_ours.forward(&x, None).mse_loss(&y, tch::Reduction::Mean));
    }
    assert_eq!(ours.steps, 40);
    let theirs = vs_torch.variables();
    for n in &names {
        let bits = |t: &Tensor| -> Vec<u32> {
            let v = Vec::<f32>::try_from(t.flatten(0, -1)).unwrap();
            v.into_iter().map(f32::to_bits).collect()
        };
        let (a, b) = (bits(&theirs[n]), bits(&vars[n]));
        let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        assert_eq!(
            differ,
            0,
            "{n}: {differ} of {} weights differ from libtorch's Adam",
            a.len()
        );
    }
}
