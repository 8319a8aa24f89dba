//! A learner node's side of restarts and hot-swaps, shared by every learner role.
//!
//! - The incoming side of a swap shadows: it answers every state (the supervisor ignores it
//!   until it is authorized), and reports ready once it has kept up for [`SHADOW_TICKS`].
//! - `Checkpoint` for this incarnation asks for a hand-over checkpoint, written on tmpfs
//!   ([`reflex_runtime::swap::handover_checkpoint`]).
//! - `Authorize` says whose the node's checkpoint is: this process's only while it is the
//!   authorized one, never again once another incarnation has taken over.

use std::path::PathBuf;

use reflex_runtime::node::NodeContext;
use reflex_runtime::samples::{ControlCommand, GraphControl};
use reflex_runtime::topic::{TopicError, TopicSubscriber};

/// States an incoming learner answers in shadow mode before it reports ready.
pub const SHADOW_TICKS: u64 = 10;

/// One learner process's place in its node's succession.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SwapRole {
    node: u32,
    incarnation: u32,
    incoming: bool,
    owns_checkpoint: bool,
    superseded: bool,
    shadow_answered: u64,
}

impl SwapRole {
    /// This process's role: incoming (shadowing) when started by a swap.
    pub fn of(ctx: &NodeContext) -> Self {
        let incoming = ctx.swap_checkpoint.is_some();
        Self {
            node: ctx.index,
            incarnation: ctx.incarnation,
            incoming,
            owns_checkpoint: !incoming,
            superseded: false,
            shadow_answered: 0,
        }
    }

    /// Whether this process is the incoming side of a swap (it reports ready after
    /// shadowing, not at start).
    pub fn incoming(&self) -> bool {
        self.incoming
    }

    /// This process's incarnation (what its commands carry).
    pub fn incarnation(&self) -> u32 {
        self.incarnation
    }

    /// Whether the node's checkpoint is this process's to write.
    pub fn owns_checkpoint(&self) -> bool {
        self.owns_checkpoint
    }

    /// Reads the launcher's commands: authority changes are applied here; returns where
    /// to write the hand-over checkpoint if this incarnation was asked for one.
    pub fn read_control(
        &mut self,
        ctx: &NodeContext,
        control: &TopicSubscriber<GraphControl>,
    ) -> Result<Option<PathBuf>, TopicError> {
        let mut requests: Vec<GraphControl> = Vec::new();
        control.drain(|c| requests.push(*c))?;
        let mut checkpoint = None;
        for c in requests.into_iter().filter(|c| c.target_node == self.node) {
            if c.command == ControlCommand::Checkpoint as u32
                && c.target_incarnation == self.incarnation
            {
                let dir = reflex_runtime::swap::handover_dir(&ctx.run_dir, &ctx.domain);
                checkpoint = Some(reflex_runtime::swap::handover_checkpoint(
                    &dir,
                    ctx.name(),
                    self.incarnation,
                ));
            } else if c.command == ControlCommand::Authorize as u32 {
                if c.target_incarnation == self.incarnation {
                    self.owns_checkpoint = true;
                } else if !self.superseded {
                    self.superseded = true;
                    self.owns_checkpoint = false;
                    eprintln!(
                        "{}: incarnation {} hands over to incarnation {}",
                        ctx.name(),
                        self.incarnation,
                        c.target_incarnation
                    );
                }
            }
        }
        Ok(checkpoint)
    }

    /// Counts one answered state; `true` exactly once, when an incoming learner has kept
    /// up for [`SHADOW_TICKS`] and should report ready.
    pub fn answered(&mut self) -> bool {
        if !self.incoming || self.shadow_answered >= SHADOW_TICKS {
            return false;
        }
        self.shadow_answered += 1;
        self.shadow_answered == SHADOW_TICKS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn role(incoming: bool) -> SwapRole {
        SwapRole {
            node: 2,
            incarnation: 1,
            incoming,
            owns_checkpoint: !incoming,
            superseded: false,
            shadow_answered: 0,
        }
    }

    #[test]
    fn an_incoming_learner_is_ready_once_after_keeping_up() {
        let mut r = role(true);
        let ready: Vec<bool> = (0..25).map(|_| r.answered()).collect();
        assert_eq!(ready.iter().filter(|b| **b).count(), 1);
        assert!(ready[SHADOW_TICKS as usize - 1]);
        let mut r = role(false);
        assert!((0..25).all(|_| !r.answered()));
        assert!(r.owns_checkpoint() && !role(true).owns_checkpoint());
    }
}
