//! Node roles: what a built-in node kind publishes, subscribes to, and how it runs.
//!
//! The runtime does not depend on the crates that implement roles (that would be a cycle);
//! each role crate exports a [`RoleSpec`] and the `reflex` binary hands the list to the
//! launcher and the node entry point.

use crate::node::NodeContext;

/// What a role's `run` function returns: any error, reported with context by the binary.
pub type RoleResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

/// A built-in node kind.
#[derive(Clone, Copy)]
pub struct RoleSpec {
    /// The name used in graph files (`role = "..."`).
    pub name: &'static str,
    /// One line for `reflex roles`.
    pub summary: &'static str,
    /// Topics the role publishes (relative names).
    pub publishes: &'static [&'static str],
    /// Topics the role subscribes to (relative names).
    pub subscribes: &'static [&'static str],
    /// Whether this role drives the graph's clock (the world simulation). A graph has
    /// exactly one clock node.
    pub clock: bool,
    /// Whether the role works outside the control loop (the recorder): it never gets the
    /// realtime priority, so it cannot delay a tick.
    pub background: bool,
    /// Checks the node's `[params]` table before anything starts; the error names the field.
    pub validate_params: fn(&toml::Table) -> Result<(), String>,
    /// The node's main loop, run inside its own process.
    pub run: fn(NodeContext) -> RoleResult,
}

impl core::fmt::Debug for RoleSpec {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RoleSpec")
            .field("name", &self.name)
            .finish()
    }
}

/// Deserializes a role's params table into its typed config, with an error that names the
/// offending field. Roles use this in `validate_params` and at start-up.
pub fn parse_params<T: serde::de::DeserializeOwned>(params: &toml::Table) -> Result<T, String> {
    // Round-trip through TOML text so that serde's `deny_unknown_fields` and type errors
    // report the key by name.
    let text = toml::to_string(params).map_err(|e| e.to_string())?;
    toml::from_str::<T>(&text).map_err(|e| {
        let message = e.message().trim().to_string();
        // Type errors point at the value; name its key, which the message leaves out.
        let key = e.span().and_then(|span| {
            let line_start = text[..span.start.min(text.len())]
                .rfind('\n')
                .map_or(0, |i| i + 1);
            let line = text[line_start..].lines().next()?;
            let (key, _) = line.split_once('=')?;
            Some(key.trim().trim_matches('"').to_string())
        });
        match key {
            Some(key) if !key.is_empty() && !message.contains(&format!("`{key}`")) => {
                format!("{key}: {message}")
            }
            _ => message,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Cfg {
        units: usize,
        decay: f64,
    }

    #[test]
    fn errors_name_the_key() {
        let t: toml::Table = toml::from_str("units = \"six\"\ndecay = 0.5").unwrap();
        let e = parse_params::<Cfg>(&t).unwrap_err();
        assert!(e.starts_with("units: "), "{e}");
        let t: toml::Table = toml::from_str("units = 6\ndecay = 0.5\nextra = 1").unwrap();
        let e = parse_params::<Cfg>(&t).unwrap_err();
        assert!(e.contains("extra"), "{e}");
    }
}
