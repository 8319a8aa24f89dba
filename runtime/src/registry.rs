//! What a reflex binary offers: its roles and its built-in graphs.
//!
//! The `reflex` binary builds one from every crate's registration; a user's binary
//! builds its own, adds its roles and hands it to the CLI, and the same binary then
//! launches, checks and runs nodes of both.

use crate::role::RoleSpec;

/// Roles and built-in graphs, by name.
#[derive(Debug, Clone, Default)]
pub struct Registry {
    roles: Vec<RoleSpec>,
    graphs: Vec<(&'static str, &'static str)>,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a role. A role of the same name for the same world replaces the earlier one.
    pub fn role(&mut self, spec: RoleSpec) -> &mut Self {
        self.roles
            .retain(|r| !(r.name == spec.name && r.world == spec.world));
        self.roles.push(spec);
        self
    }

    /// Adds a built-in graph: `reflex launch <name>` finds it from any directory.
    pub fn graph(&mut self, name: &'static str, toml: &'static str) -> &mut Self {
        self.graphs.retain(|(n, _)| *n != name);
        self.graphs.push((name, toml));
        self
    }

    /// Every role.
    pub fn roles(&self) -> &[RoleSpec] {
        &self.roles
    }

    /// Every built-in graph, `(name, text)`.
    pub fn graphs(&self) -> &[(&'static str, &'static str)] {
        &self.graphs
    }

    /// The topic catalogue: the framework's topics, then every role's ports' defaults.
    pub fn catalogue(&self) -> Vec<crate::catalogue::CatalogueTopic> {
        crate::catalogue::of_roles(&self.roles)
    }

    /// The role `name` for `world` (its variant for that world, else its world-free
    /// entry).
    pub fn find(&self, name: &str, world: Option<&str>) -> Option<&RoleSpec> {
        crate::graph::find_role(&self.roles, name, world)
    }
}
