//! Single-thread DQN training throughput of candle-nn (CPU, f32).
//!
//! Network: MLP 26 -> 64 -> 64 -> 5, ReLU after both hidden layers, linear output.
//! One "update" is:
//!   1. acting: online-net forward on one state (1x26) + argmax, read back to the host;
//!   2. target: frozen target-net copy (no grad) on 64 next-states,
//!      y = r + 0.99 * max_a Q_target(s', a) * (1 - done);
//!   3. online-net forward on 64 states, gather Q(s, a), MSE loss against y;
//!   4. backward + one AdamW step (lr 2.5e-4, weight_decay 0, i.e. plain Adam).
//! Data (256 batches) is pre-generated from a fixed-seed RNG and cycled, so it is not timed.
//! Reports updates/s for 5 repetitions of 2000 updates after 200 warm-up updates.

use candle_core::{DType, Device, Module, Result, Tensor, D};
use candle_nn::{linear, AdamW, Linear, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use std::time::Instant;

const OBS: usize = 26;
const HIDDEN: usize = 64;
const ACTIONS: usize = 5;
const BATCH: usize = 64;
const GAMMA: f64 = 0.99;
const N_BATCHES: usize = 256;
const WARMUP: usize = 200;
const REPS: usize = 5;
const UPDATES_PER_REP: usize = 2000;

struct Mlp { l1: Linear, l2: Linear, l3: Linear }

impl Mlp {
    fn new(vb: VarBuilder) -> Result<Self> {
        Ok(Self { l1: linear(OBS, HIDDEN, vb.pp("l1"))?, l2: linear(HIDDEN, HIDDEN, vb.pp("l2"))?, l3: linear(HIDDEN, ACTIONS, vb.pp("l3"))? })
    }
    /// A frozen copy: fresh storage, no variables, so nothing is tracked for backprop.
    fn frozen_copy(&self) -> Result<Self> {
        let c = |l: &Linear| -> Result<Linear> {
            Ok(Linear::new(l.weight().copy()?.detach(), l.bias().map(|b| b.copy().map(|b| b.detach())).transpose()?))
        };
        Ok(Self { l1: c(&self.l1)?, l2: c(&self.l2)?, l3: c(&self.l3)? })
    }
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.l3.forward(&self.l2.forward(&self.l1.forward(x)?.relu()?)?.relu()?)
    }
}

/// Pre-generated replay data for one update.
struct Batch { act_state: Tensor, states: Tensor, next_states: Tensor, actions: Tensor, rewards: Tensor, not_done: Tensor }

/// SplitMix64: tiny fixed-seed RNG, so the data needs no extra dependency.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f32 { (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32 }
    fn vec(&mut self, n: usize) -> Vec<f32> { (0..n).map(|_| self.unit() * 2.0 - 1.0).collect() }
}

fn make_batches(dev: &Device) -> Result<Vec<Batch>> {
    let mut rng = Rng(0x5EED);
    (0..N_BATCHES).map(|_| {
        let actions: Vec<u32> = (0..BATCH).map(|_| (rng.next_u64() % ACTIONS as u64) as u32).collect();
        let not_done: Vec<f32> = (0..BATCH).map(|_| if rng.unit() < 0.05 { 0.0 } else { 1.0 }).collect();
        Ok(Batch {
            act_state: Tensor::from_vec(rng.vec(OBS), (1, OBS), dev)?,
            states: Tensor::from_vec(rng.vec(BATCH * OBS), (BATCH, OBS), dev)?,
            next_states: Tensor::from_vec(rng.vec(BATCH * OBS), (BATCH, OBS), dev)?,
            actions: Tensor::from_vec(actions, (BATCH, 1), dev)?,
            rewards: Tensor::from_vec(rng.vec(BATCH), BATCH, dev)?,
            not_done: Tensor::from_vec(not_done, BATCH, dev)?,
        })
    }).collect()
}

/// TD loss on one batch (used only outside the timed loops, as a sanity check that training moves).
fn td_loss(online: &Mlp, target: &Mlp, b: &Batch) -> Result<Tensor> {
    let q_next = target.forward(&b.next_states)?.max(D::Minus1)?;
    let y = (&b.rewards + ((q_next * &b.not_done)? * GAMMA)?)?.detach();
    let q = online.forward(&b.states)?.gather(&b.actions, 1)?.squeeze(1)?;
    candle_nn::loss::mse(&q, &y)
}

/// One DQN update; returns the chosen action so the acting pass cannot be optimised away.
fn update(online: &Mlp, target: &Mlp, opt: &mut AdamW, b: &Batch) -> Result<u32> {
    let action = online.forward(&b.act_state)?.argmax(D::Minus1)?.squeeze(0)?.to_scalar::<u32>()?;
    opt.backward_step(&td_loss(online, target, b)?)?;
    Ok(action)
}

fn main() -> Result<()> {
    // Before any candle/rayon call: candle's CPU matmul and its rayon pools size themselves
    // from RAYON_NUM_THREADS (CANDLE_NUM_THREADS only sizes the quantized ARM kernel pool).
    std::env::set_var("RAYON_NUM_THREADS", "1");
    std::env::set_var("CANDLE_NUM_THREADS", "1");
    println!("candle get_num_threads() = {}", candle_core::utils::get_num_threads());

    let dev = Device::Cpu;
    let varmap = VarMap::new();
    let online = Mlp::new(VarBuilder::from_varmap(&varmap, DType::F32, &dev))?;
    let target = online.frozen_copy()?;
    let params = ParamsAdamW { lr: 2.5e-4, weight_decay: 0.0, ..Default::default() };
    let mut opt = AdamW::new(varmap.all_vars(), params)?;
    let batches = make_batches(&dev)?;
    let loss0 = td_loss(&online, &target, &batches[0])?.to_scalar::<f32>()?;

    let mut sink = 0u64;
    let mut i = 0usize;
    let mut run = |n: usize, sink: &mut u64| -> Result<f64> {
        let t0 = Instant::now();
        for _ in 0..n {
            *sink += update(&online, &target, &mut opt, &batches[i % N_BATCHES])? as u64;
            i += 1;
        }
        Ok(n as f64 / t0.elapsed().as_secs_f64())
    };
    run(WARMUP, &mut sink)?;
    let mut rates = Vec::with_capacity(REPS);
    println!("\n| repetition | updates | updates/s |\n|---:|---:|---:|");
    for r in 0..REPS {
        let rate = run(UPDATES_PER_REP, &mut sink)?;
        println!("| {} | {} | {:.1} |", r + 1, UPDATES_PER_REP, rate);
        rates.push(rate);
    }
    rates.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let median = rates[REPS / 2];
    println!("| **median** | | **{median:.1}** |\n");
    let threads = std::fs::read_to_string("/proc/self/status").ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("Threads:")).map(|l| l.split_whitespace().nth(1).unwrap_or("?").to_string()));
    let loss1 = td_loss(&online, &target, &batches[0])?.to_scalar::<f32>()?;
    println!("TD loss on batch 0: {loss0:.4} before, {loss1:.4} after training");
    println!("OS threads in process: {} (action checksum {sink})", threads.as_deref().unwrap_or("n/a"));
    println!("median_updates_per_s={median:.1}");
    Ok(())
}
