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
mod reference;
mod topic_cmd;
mod types_cmd;

pub use cli::main;
pub use reflex_runtime::registry::Registry;

/// Every built-in role and graph.
pub fn builtin_registry() -> Registry {
    let mut r = Registry::new();
    reflex_sensors::register(&mut r);
    reflex_learners::register(&mut r);
    reflex_actuators::register(&mut r);
    reflex_recordings::register(&mut r);
    for (name, text) in [
        ("trailer", include_str!("../graphs/trailer.toml")),
        ("nav", include_str!("../graphs/nav.toml")),
        (
            "turtlebot-stage1",
            include_str!("../graphs/turtlebot-stage1.toml"),
        ),
        (
            "turtlebot-stage2",
            include_str!("../graphs/turtlebot-stage2.toml"),
        ),
        (
            "turtlebot-stage3",
            include_str!("../graphs/turtlebot-stage3.toml"),
        ),
        (
            "turtlebot-stage4",
            include_str!("../graphs/turtlebot-stage4.toml"),
        ),
        (
            "trailer-replay",
            include_str!("../graphs/trailer-replay.toml"),
        ),
    ] {
        r.graph(name, text);
    }
    r
}
