//! reflex as a library: the command line ([`main`]) over a [`Registry`] of roles and
//! graphs. The `reflex` binary is [`main`] with [`builtin_registry`]; a binary of your own
//! adds its roles to the built-in registry and hands it over:
//!
//! ```no_run
//! fn main() -> std::process::ExitCode {
//!     let mut registry = reflex::builtin_registry();
//!     // registry.role(RoleSpec::of::<MyImuDriver>());
//!     reflex::main(registry)
//! }
//! ```
//!
//! It then launches, checks and records graphs that use both, and re-executes itself as
//! every node, theirs included.

mod cli;
mod eval;
mod fake_robot;
mod reference;
mod topic_cmd;
mod types_cmd;

pub use cli::main;
pub use reflex_runtime::registry::Registry;

/// Every built-in role and graph: the framework's world-free roles, then one line per
/// world.
pub fn builtin_registry() -> Registry {
    let mut r = Registry::new();
    reflex_recordings::register(&mut r);
    reflex_zenoh::register(&mut r);
    reflex_trailer::register(&mut r);
    reflex_nav::register(&mut r);
    reflex_turtlebot::register(&mut r);
    r
}
