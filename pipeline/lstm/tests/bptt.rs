//! Issue 23: the eight LSTMs' gradients from `dyad-bptt` (our own forward and backward pass
//! through time, no libtorch) against libtorch's autograd on the same weights and batch, every
//! parameter tensor to `dyad_tolerance::BPTT_GRADIENT_RELATIVE`; and the weights move between
//! the two unchanged (`GroupedLstm`'s tensors are `dyad_bptt::Params`' layout).

use dyad_bptt::{loss_and_grad, Batch, Dims, Params, Scratch};
use dyad_lstm::GroupedLstm;
use dyad_tolerance::{BPTT_GRADIENT_RELATIVE, TRAINING_CURVE_RELATIVE};
use tch::{nn, Device, Kind, Tensor};

fn values(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.detach().flatten(0, -1)).unwrap()
}

fn params_of(l: &GroupedLstm) -> Params {
    Params {
        w_ih: values(&l.w_ih),
        w_hh: values(&l.w_hh),
        b_ih: values(&l.b_ih),
        b_hh: values(&l.b_hh),
        head_w: values(&l.head_w),
        head_b: values(&l.head_b),
        head_x: vec![],
    }
}

/// ‖a − b‖ / ‖b‖ in f64.
fn relative(a: &[f32], b: &[f32]) -> f64 {
    let diff: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
    let norm: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
    (diff / norm).sqrt()
}

#[test]
fn gradients_match_libtorchs_autograd_on_every_parameter() {
    tch::set_num_threads(1);
    tch::manual_seed(3);
    let vs = nn::VarStore::new(Device::Cpu);
    let lstm = GroupedLstm::new(&vs.root(), 0);
    // More windows than `dyad_bptt::CHUNK_WINDOWS`, not a multiple of it: the gradients of
    // chunks of the batch added up, the last chunk shorter.
    let (b, t) = (150usize, 50usize);
    assert!(b > 2 * dyad_bptt::CHUNK_WINDOWS && b % dyad_bptt::CHUNK_WINDOWS != 0);
    // Inputs and targets of a normalised batch's size; weights scaled up so the gates leave
    // their linear range (saturated sigmoids and tanh are where a wrong derivative shows).
    tch::no_grad(|| {
        for w in [&lstm.w_ih, &lstm.w_hh] {
            let _ = w.shallow_clone().g_mul_scalar_(4.0);
        }
    });
    let x = Tensor::randn([b as i64, t as i64, 8], (Kind::Float, Device::Cpu));
    let y = Tensor::randn([b as i64, t as i64, 8], (Kind::Float, Device::Cpu));
    let loss = lstm.forward(&x, None).mse_loss(&y, tch::Reduction::Mean);
    loss.backward();
    let theirs = [
        &lstm.w_ih,
        &lstm.w_hh,
        &lstm.b_ih,
        &lstm.b_hh,
        &lstm.head_w,
        &lstm.head_b,
    ]
    .map(|p| values(&p.grad()));

    let d = Dims::ST;
    let p = params_of(&lstm);
    let (xs, ys) = (values(&x), values(&y));
    let batch = Batch {
        x: &xs,
        y: &ys,
        windows: b,
        steps: t,
    };
    for threads in [1, 3] {
        let mut grads = Params::zeros(d);
        let mut scratch = Scratch::default();
        let ours = loss_and_grad(d, &p, &batch, &mut grads, &mut scratch, threads).unwrap();
        let want = loss.double_value(&[]);
        assert!(
            ((ours - want) / want).abs() < BPTT_GRADIENT_RELATIVE,
            "loss {ours} against libtorch's {want}"
        );
        let names = ["w_ih", "w_hh", "b_ih", "b_hh", "head_w", "head_b"];
        for ((name, ours), theirs) in names.iter().zip(grads.tensors()).zip(&theirs) {
            let r = relative(ours, theirs);
            eprintln!("{threads} threads: {name} relative error {r:.2e}");
            assert!(
                r <= BPTT_GRADIENT_RELATIVE,
                "{name}: relative error {r:.2e} at {threads} threads"
            );
        }
    }
}

/// With the patient's identity (its one-hot as three more inputs of every gate and every head,
/// `Dims::with_identity`), against `GroupedLstm`'s identity weights; and the validation pass
/// (`dyad_bptt::loss`) gives the training pass's loss.
#[test]
fn the_identitys_gradients_match_and_the_validation_pass_gives_the_same_loss() {
    tch::set_num_threads(1);
    tch::manual_seed(4);
    // Two chunks of the batch (`dyad_bptt::CHUNK_WINDOWS`), the second shorter.
    let (b, t, patients) = (100usize, 50usize, 3usize);
    assert!(b > dyad_bptt::CHUNK_WINDOWS && b < 2 * dyad_bptt::CHUNK_WINDOWS);
    let vs = nn::VarStore::new(Device::Cpu);
    let lstm = GroupedLstm::new(&vs.root(), patients);
    let id = lstm.identity.as_ref().unwrap();
    tch::no_grad(|| {
        // The output biases start at zero; give them values so their path is exercised.
        id.outputs
            .shallow_clone()
            .copy_(&Tensor::randn([8, 3], (Kind::Float, Device::Cpu)));
    });
    let who: Vec<Option<usize>> = (0..b).map(|i| Some(i % patients)).collect();
    let onehot = dyad_lstm::one_hot(&who, patients);
    let x = Tensor::randn([b as i64, t as i64, 8], (Kind::Float, Device::Cpu));
    let y = Tensor::randn([b as i64, t as i64, 8], (Kind::Float, Device::Cpu));
    let loss = lstm.forward(&x, Some(&onehot)).mse_loss(&y, tch::Reduction::Mean);
    loss.backward();
    let d = Dims::with_identity(patients);
    // w_ih's rows with the identity's gate biases after the joints, as the native engine
    // lays them (and libtorch's LSTM sees them: more inputs).
    let interleave = |w: &Tensor, i: &Tensor| values(&Tensor::cat(&[w.detach(), i.detach()], 2));
    let mut p = params_of(&lstm);
    p.w_ih = interleave(&lstm.w_ih, &id.gates);
    p.head_x = values(&id.outputs);
    let xs: Vec<f32> = values(&Tensor::cat(
        &[
            x.shallow_clone(),
            onehot.unsqueeze(1).expand([b as i64, t as i64, 3], false),
        ],
        2,
    ));
    let ys = values(&y);
    let batch = Batch {
        x: &xs,
        y: &ys,
        windows: b,
        steps: t,
    };
    let mut grads = Params::zeros(d);
    let mut scratch = Scratch::default();
    let ours = loss_and_grad(d, &p, &batch, &mut grads, &mut scratch, 2).unwrap();
    let want = loss.double_value(&[]);
    assert!(
        ((ours - want) / want).abs() < BPTT_GRADIENT_RELATIVE,
        "loss {ours} against {want}"
    );
    let theirs = [
        interleave(&lstm.w_ih.grad(), &id.gates.grad()),
        values(&lstm.w_hh.grad()),
        values(&lstm.b_ih.grad()),
        values(&lstm.b_hh.grad()),
        values(&lstm.head_w.grad()),
        values(&lstm.head_b.grad()),
        values(&id.outputs.grad()),
    ];
    for ((name, ours), theirs) in dyad_bptt::NAMES.iter().zip(grads.tensors()).zip(&theirs) {
        let r = relative(ours, theirs);
        assert!(r <= BPTT_GRADIENT_RELATIVE, "{name}: relative error {r:.2e}");
    }
    let validation = dyad_bptt::loss(d, &p, &batch, &mut scratch, 2).unwrap();
    assert_eq!(validation.to_bits(), ours.to_bits(), "one forward pass, one loss");
}

#[test]
fn a_batch_or_model_of_the_wrong_size_is_refused_naming_it() {
    let d = Dims::ST;
    let p = Params::zeros(d);
    let (x, y) = (vec![0.0; 2 * 50 * 8], vec![0.0; 2 * 50 * 7]);
    let batch = Batch {
        x: &x,
        y: &y,
        windows: 2,
        steps: 50,
    };
    let err = loss_and_grad(d, &p, &batch, &mut Params::zeros(d), &mut Scratch::default(), 2).unwrap_err();
    assert_eq!(
        err.to_string(),
        "y has 700 values, a batch of 2 windows of 50 steps needs 800"
    );
    let mut short = Params::zeros(d);
    short.head_b.pop();
    let err = loss_and_grad(
        d,
        &short,
        &batch,
        &mut Params::zeros(d),
        &mut Scratch::default(),
        2,
    )
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "params.head_b has 7 values, the model's shape needs 8"
    );
}

/// Training on it follows libtorch's: forty Adam steps on the same batches from the same
/// weights (learning rate on a cosine, as the folds train), each step's loss within
/// `TRAINING_CURVE_RELATIVE` of libtorch's, and the weights still that close at the end.
#[test]
fn forty_adam_steps_follow_libtorchs_loss_curve() {
    tch::set_num_threads(1);
    tch::manual_seed(9);
    let vs = nn::VarStore::new(Device::Cpu);
    let lstm = GroupedLstm::new(&vs.root(), 0);
    let mut names: Vec<String> = vs.variables().keys().cloned().collect();
    names.sort();
    let vars = vs.variables();
    let mut torch = dyad_lstm::Adam::new(names.iter().map(|n| vars[n].shallow_clone()).collect(), 3e-3);
    let d = Dims::ST;
    let mut p = params_of(&lstm);
    let mut ours = dyad_bptt::Adam::new(d);
    let (mut grads, mut scratch) = (Params::zeros(d), Scratch::default());
    let (b, t) = (32usize, 50usize);
    // A learnable target (a smoothed copy of the inputs), so the losses fall as training goes.
    let mut worst = 0.0f64;
    for step in 0..40 {
        let x = Tensor::randn([b as i64, t as i64, 8], (Kind::Float, Device::Cpu));
        let y = x.cumsum(1, Kind::Float) / (t as f64).sqrt();
        let lr = 3e-3 * 0.5 * (1.0 + (std::f64::consts::PI * step as f64 / 40.0).cos());
        torch.set_lr(lr);
        let loss = lstm.forward(&x, None).mse_loss(&y, tch::Reduction::Mean);
        let theirs = loss.double_value(&[]);
        torch.backward_step(&loss);
        let (xs, ys) = (values(&x), values(&y));
        let batch = Batch {
            x: &xs,
            y: &ys,
            windows: b,
            steps: t,
        };
        let mine = loss_and_grad(d, &p, &batch, &mut grads, &mut scratch, 2).unwrap();
        ours.step(&mut p, &grads, lr);
        worst = worst.max(((mine - theirs) / theirs).abs());
    }
    eprintln!("worst relative difference of a step's loss: {worst:.2e}");
    assert!(
        worst <= TRAINING_CURVE_RELATIVE,
        "the losses parted by {worst:.2e}"
    );
    let end = params_of(&lstm);
    for (name, (a, b)) in ["w_ih", "w_hh", "b_ih", "b_hh", "head_w", "head_b"]
        .iter()
        .zip(p.tensors().into_iter().zip(end.tensors()))
    {
        let r = relative(a, b);
        eprintln!("after 40 steps: {name} relative difference {r:.2e}");
        assert!(r <= TRAINING_CURVE_RELATIVE, "{name}: {r:.2e}");
    }
}
