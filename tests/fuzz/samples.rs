//! Samples of the right size with insane content, on every topic a role subscribes to:
//! each world's state (learners, supervisor), its command (supervisor, bridge, the
//! simulation's `within_limits`). A sample is a real one with some of its numbers, found
//! through its message description, replaced by the values that break code: NaN, ±∞,
//! ±1e300, the integer extremes, odd bits.
//!
//! The property: [`WorldState::check`] never panics; a state it passes is one every
//! consumer can act on without a panic and without poisoning what it learns (Q-values,
//! weights stay finite); and whatever the inputs, what goes to the actuators is finite and
//! within the command type's limits. The process-level test of the same rules is
//! `tests/safety.rs` (`insane_states_are_answered_safely_...`).

use proptest::prelude::*;
use rand::SeedableRng;

use reflex_actuators::supervisor::{SafetySupervisor, SupervisorConfig, WorldView};
use reflex_actuators::supervisor_node::SupervisedState;
use reflex_learners::dqn::{DqnAgent, DqnConfig};
use reflex_learners::dqn_node::{DqnLearner, fill_inputs, input_width};
use reflex_learners::hougen::{HougenConfig, HougenLearner, HougenVariant, TrailerLearner};
use reflex_learners::task::{EpisodicTask, FeatureOptions, TabularTask, TrialTask};
use reflex_learners::td_lambda::{TdControlConfig, TdControlLearner};
use reflex_runtime::actuation::Actuation;
use reflex_runtime::message::{Described, FieldType, MessageType, Primitive, bytes_of};
use reflex_runtime::world::WorldState;

/// A value that breaks code, for one number of a sample.
#[derive(Debug, Clone, Copy)]
pub enum Insane {
    Zero,
    One,
    Small(u8),
    MinusOne,
    Max,
    Min,
    Nan,
    Inf,
    NegInf,
    Huge,
    NegHuge,
    Tiny,
    Bits(u64),
}

fn insane() -> impl Strategy<Value = Insane> {
    prop_oneof![
        Just(Insane::Zero),
        Just(Insane::One),
        any::<u8>().prop_map(|v| Insane::Small(v % 8)),
        Just(Insane::MinusOne),
        Just(Insane::Max),
        Just(Insane::Min),
        Just(Insane::Nan),
        Just(Insane::Inf),
        Just(Insane::NegInf),
        Just(Insane::Huge),
        Just(Insane::NegHuge),
        Just(Insane::Tiny),
        any::<u64>().prop_map(Insane::Bits),
    ]
}

/// Some numbers of a sample, each replaced by an [`Insane`] value.
pub type Edits = Vec<(prop::sample::Index, Insane)>;

fn edits() -> impl Strategy<Value = Edits> {
    prop::collection::vec((any::<prop::sample::Index>(), insane()), 0..4)
}

/// Every number of a message: its byte offset and type, arrays and nested messages
/// flattened.
fn numbers(ty: &MessageType, base: usize, out: &mut Vec<(usize, Primitive)>) {
    fn walk(t: &FieldType, at: usize, out: &mut Vec<(usize, Primitive)>) {
        match t {
            FieldType::Primitive(p) => out.push((at, *p)),
            FieldType::Time => out.push((at, Primitive::U64)),
            FieldType::Array { elem, len } => {
                (0..*len).for_each(|i| walk(elem, at + i * elem.size(), out));
            }
            FieldType::Message(m) => numbers(m, at, out),
        }
    }
    for f in &ty.fields {
        walk(&f.ty, base + f.offset, out);
    }
}

fn value_bytes(p: Primitive, v: Insane) -> Vec<u8> {
    macro_rules! int {
        ($t:ty) => {
            match v {
                Insane::Zero => 0 as $t,
                Insane::One => 1 as $t,
                Insane::Small(s) => s as $t,
                Insane::MinusOne | Insane::NegInf | Insane::NegHuge => (0 as $t).wrapping_sub(1),
                Insane::Max | Insane::Inf | Insane::Huge => <$t>::MAX,
                Insane::Min | Insane::Nan | Insane::Tiny => <$t>::MIN,
                Insane::Bits(b) => b as $t,
            }
            .to_ne_bytes()
            .to_vec()
        };
    }
    macro_rules! float {
        ($t:ty, $huge:expr, $tiny:expr, $from_bits:expr) => {
            match v {
                Insane::Zero => 0.0,
                Insane::One => 1.0,
                Insane::Small(s) => <$t>::from(s),
                Insane::MinusOne => -1.0,
                Insane::Max => <$t>::MAX,
                Insane::Min => <$t>::MIN,
                Insane::Nan => <$t>::NAN,
                Insane::Inf => <$t>::INFINITY,
                Insane::NegInf => <$t>::NEG_INFINITY,
                Insane::Huge => $huge,
                Insane::NegHuge => -$huge,
                Insane::Tiny => $tiny,
                Insane::Bits(b) => $from_bits(b),
            }
            .to_ne_bytes()
            .to_vec()
        };
    }
    match p {
        Primitive::U8 => int!(u8),
        Primitive::I8 => int!(i8),
        Primitive::U16 => int!(u16),
        Primitive::I16 => int!(i16),
        Primitive::U32 => int!(u32),
        Primitive::I32 => int!(i32),
        Primitive::U64 => int!(u64),
        Primitive::I64 => int!(i64),
        Primitive::F32 => float!(f32, 1e30, 1e-40, |b: u64| f32::from_bits(b as u32)),
        Primitive::F64 => float!(f64, 1e300, 1e-310, f64::from_bits),
    }
}

/// `base` with `edits` applied to its numbers.
pub fn edited<T: Described + Copy>(base: &T, edits: &Edits) -> T {
    let ty = T::message_type();
    let mut bytes = bytes_of(base).to_vec();
    let mut at = Vec::new();
    numbers(ty, 0, &mut at);
    for (i, v) in edits {
        let (offset, p) = at[i.index(at.len())];
        bytes[offset..offset + p.size()].copy_from_slice(&value_bytes(p, *v));
    }
    ty.read(&bytes).expect("a value of the type's own size")
}

/// Fails unless every control of `c` is finite and within its type's limit.
fn within_limits<C: Actuation>(c: &C, what: &str) -> Result<(), TestCaseError> {
    for (i, control) in C::CONTROLS.iter().enumerate() {
        let v = c.get(i);
        prop_assert!(
            v.is_finite() && v.abs() <= control.limit,
            "{what}: {} = {v}, limit {}",
            control.name,
            control.limit
        );
    }
    Ok(())
}

/// The command path for one tick: the bridge and the simulation take any command safely,
/// and the supervisor's answer to `proposal` in the world `s` shows is within limits.
fn supervised<S: SupervisedState>(
    supervisor: &mut SafetySupervisor<S::Command>,
    s: &S,
    sane: bool,
    proposal: &S::Command,
) -> Result<(), TestCaseError> {
    within_limits(&proposal.within_limits(), "the simulation's within_limits")?;
    within_limits(
        &reflex_actuators::bridge::apply(proposal).within_limits(),
        "the bridge's command as the simulation applies it",
    )?;
    let view = if sane { s.view() } else { WorldView::default() };
    let d = supervisor.decide(Some(proposal), &view);
    within_limits(&d.command, "the supervisor's command")
}

fn supervisor<C: Actuation>() -> SafetySupervisor<C> {
    SafetySupervisor::new(&SupervisorConfig {
        proximity_stop_m: Some(0.2),
        ..SupervisorConfig::default()
    })
}

/// A run of `n` states from `base`, each edited, with steps counting up from 0 so the
/// learners see transitions.
fn episode<S: WorldState>(
    base: S,
    set_step: fn(&mut S, u32),
) -> impl Strategy<Value = Vec<(S, S::Command)>> {
    let command = S::Command::default();
    prop::collection::vec((edits(), edits()), 1..12).prop_map(move |steps| {
        steps
            .iter()
            .enumerate()
            .map(|(i, (state_edits, command_edits))| {
                let mut s = base;
                set_step(&mut s, i as u32);
                (edited(&s, state_edits), edited(&command, command_edits))
            })
            .collect()
    })
}

/// The trailer world: Hougen's learner and the supervisor.
pub fn trailer_property(
    states: Vec<(reflex_trailer::TrailerState, reflex_trailer::TrailerCommand)>,
) -> Result<(), TestCaseError> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut learner = HougenLearner::new(
        HougenConfig::of(HougenVariant::LearnedCooperative, 8),
        &mut rng,
    );
    let mut sup = supervisor();
    for (s, proposal) in &states {
        let sane = s.check().is_ok();
        if sane {
            let (x, n) = s.inputs();
            prop_assert!(n <= x.len(), "{n} inputs of {}", x.len());
            match s.outcome() {
                Some(o) if o.is_terminal() => learner.end_trial(o),
                _ => {
                    let u = learner.act(&x[..learner.config().inputs.min(n)]);
                    prop_assert!(u.is_finite(), "the learner's control {u} for {s:?}");
                    let c = TrialTask::command(s, u, learner.config().throttle);
                    supervised(&mut sup, s, sane, &c)?;
                }
            }
        }
        supervised(&mut sup, s, sane, proposal)?;
    }
    let bad = learner.weights().iter().position(|w| !w.is_finite());
    prop_assert!(bad.is_none(), "weight {bad:?} is not finite");
    Ok(())
}

/// The navigation world: Sarsa(λ) and the supervisor.
pub fn nav_property(
    states: Vec<(reflex_nav::NavState, reflex_nav::NavCommand)>,
) -> Result<(), TestCaseError> {
    use reflex_nav::NavState;
    let mut learner = TdControlLearner::new(
        TdControlConfig::default(),
        NavState::STATES,
        NavState::ACTIONS,
        7,
    );
    let mut sup = supervisor();
    let mut started = false;
    for (s, proposal) in &states {
        let sane = s.check().is_ok();
        if sane {
            prop_assert!(s.index() < NavState::STATES, "state {}", s.index());
            if started {
                learner.step(s.reward(), (!s.terminal()).then_some(s.index()));
            } else {
                learner.start_episode(s.index());
                started = true;
            }
        }
        supervised(&mut sup, s, sane, proposal)?;
    }
    let bad = learner.q().values().iter().position(|q| !q.is_finite());
    prop_assert!(bad.is_none(), "Q entry {bad:?} is not finite");
    Ok(())
}

/// The TurtleBot3 world: the DQN, training on the states it is given, and the supervisor.
pub fn turtle_property(
    states: Vec<(
        reflex_turtlebot::TurtleState,
        reflex_turtlebot::TurtleCommand,
    )>,
) -> Result<(), TestCaseError> {
    let inputs = FeatureOptions {
        normalize: true,
        range_deltas: true,
        range_sectors: None,
    };
    let base = turtle_base();
    let width = input_width(&base, inputs);
    let config = DqnConfig {
        hidden: vec![16],
        batch_size: 4,
        train_start: 4,
        ..DqnConfig::default()
    };
    let agent = DqnAgent::new(config, width, base.actions(), 7).expect("a DQN");
    let mut learner = DqnLearner::new(agent, inputs, true);
    let mut sup = supervisor();
    let mut x = Vec::new();
    for (s, proposal) in &states {
        let sane = s.check().is_ok();
        if sane {
            fill_inputs(s, inputs, None, &mut x);
            let fits = x.len() == width;
            prop_assert!(
                !fits || x.iter().all(|v| v.is_finite()),
                "inputs {x:?} from {s:?}"
            );
            // A state of another shape is refused (the node counts it as insane).
            if let Ok(d) = learner.on_state(s) {
                prop_assert!(fits, "a state of another shape was taken: {s:?}");
                if let Some(a) = d.action {
                    prop_assert!(a < s.actions(), "action {a} of {}", s.actions());
                    supervised(&mut sup, s, sane, &EpisodicTask::command(s, a))?;
                }
            }
        }
        supervised(&mut sup, s, sane, proposal)?;
    }
    let mut reference = Vec::new();
    fill_inputs(&base, inputs, None, &mut reference);
    let q = learner.agent().clone().q_values(&reference);
    prop_assert!(q.iter().all(|v| v.is_finite()), "Q {q:?}");
    Ok(())
}

/// A real trailer state: the rig at the start of a trial.
pub fn trailer_base() -> reflex_trailer::TrailerState {
    let mut w = reflex_trailer::TrailerWorld::new(reflex_trailer::TrailerConfig::default());
    w.start_trial(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
    w.to_sample()
}

/// A real navigation state.
pub fn nav_base() -> reflex_nav::NavState {
    reflex_nav::NavState {
        state: 17,
        x_mm: 500.0,
        y_mm: 500.0,
        d_tar_mm: 9000.0,
        theta_tar_deg: 40.0,
        reward: -1.0,
        ..reflex_nav::NavState::default()
    }
}

/// A real TurtleBot3 state: stage 1's first.
pub fn turtle_base() -> reflex_turtlebot::TurtleState {
    use reflex_turtlebot::world::TurtleEpisodes;
    let world = reflex_turtlebot::TurtleWorld::new(reflex_turtlebot::TurtleConfig::default(), 1)
        .expect("stage 1");
    let mut s = reflex_turtlebot::TurtleState::default();
    TurtleEpisodes::new(world).state(&mut s);
    s
}

/// The strategies for the three worlds.
pub fn trailer_episode()
-> impl Strategy<Value = Vec<(reflex_trailer::TrailerState, reflex_trailer::TrailerCommand)>> {
    episode(trailer_base(), |_, _| {})
}

/// See [`trailer_episode`].
pub fn nav_episode() -> impl Strategy<Value = Vec<(reflex_nav::NavState, reflex_nav::NavCommand)>> {
    episode(nav_base(), |s, i| s.step = i)
}

/// See [`trailer_episode`].
pub fn turtle_episode() -> impl Strategy<
    Value = Vec<(
        reflex_turtlebot::TurtleState,
        reflex_turtlebot::TurtleCommand,
    )>,
> {
    episode(turtle_base(), |s, i| s.step = i)
}
