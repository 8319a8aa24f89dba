//! The reference tables, generated from the declarations they describe: every role's
//! ports and parameters (`reflex roles --markdown`, committed as `docs/roles.md`) and the
//! topic catalogue (`reflex topic catalogue --markdown`, committed as `docs/topics.md`).
//! `tests/docs.rs` fails when a committed file differs from what the command prints.

use reflex_runtime::ports::{Direction, PortDecl};
use reflex_runtime::role::{RoleKind, RoleSpec};
use serde_json::Value;

const GENERATED: &str = "<!-- Generated from the Rust declarations; do not edit. A test fails when this file differs from what the command prints. -->";

/// `docs/roles.md`: per role, its ports and its parameters (from the params' JSON schema).
pub(crate) fn roles_markdown(roles: &[RoleSpec]) -> String {
    let mut out = format!(
        "# Roles\n\n{GENERATED}\n\nWhat `reflex roles --markdown` prints: every role a graph's node can take, \
         its ports (bind one to another topic with `remap = {{ port = \"topic\" }}`) and its \
         `[params]`. A role with variants per world has one section per world.\n"
    );
    for r in roles {
        let world = r
            .world
            .map(|w| format!(" (world `{w}`)"))
            .unwrap_or_default();
        let kind = match r.kind {
            RoleKind::Loop => "control-loop node",
            RoleKind::Clock => "the graph's clock",
            RoleKind::Background => "background node, outside the loop",
        };
        let swap = if r.swappable { "; hot-swappable" } else { "" };
        out += &format!(
            "\n## `{}`{world}\n\n{}.\n\n*Kind:* {kind}{swap}.\n\n",
            r.name, r.summary
        );
        out += &ports_table(&(r.ports)());
        out += "\n";
        out += &params_table((r.params_schema)().as_value());
    }
    out
}

fn ports_table(ports: &[PortDecl]) -> String {
    if ports.is_empty() {
        return "No ports.\n".into();
    }
    let mut out =
        "| port | direction | default topic | type | what |\n|---|---|---|---|---|\n".to_string();
    for p in ports {
        let dir = match p.direction {
            Direction::Input => "in",
            Direction::Output => "out",
        };
        out += &format!(
            "| `{}` | {dir} | `{}` | `{}` | {} |\n",
            p.name,
            p.default_topic(),
            p.type_name(),
            cell(&p.doc)
        );
    }
    out
}

/// The properties of a params schema, `$ref`s and `allOf`s followed.
fn properties<'a>(schema: &'a Value, root: &'a Value, out: &mut Vec<(&'a str, &'a Value)>) {
    let schema = resolve(schema, root);
    if let Some(props) = schema.get("properties").and_then(Value::as_object) {
        out.extend(props.iter().map(|(k, v)| (k.as_str(), v)));
    }
    for part in ["allOf", "anyOf"] {
        for s in schema
            .get(part)
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            properties(s, root, out);
        }
    }
}

fn resolve<'a>(schema: &'a Value, root: &'a Value) -> &'a Value {
    match schema.get("$ref").and_then(Value::as_str) {
        Some(r) => r
            .strip_prefix("#/$defs/")
            .and_then(|name| root.get("$defs")?.get(name))
            .map_or(schema, |s| resolve(s, root)),
        None => schema,
    }
}

/// A property's type, as a reader of a graph file writes it.
fn type_of(prop: &Value, root: &Value) -> String {
    let prop = resolve(prop, root);
    if let Some(values) = prop.get("enum").and_then(Value::as_array) {
        return values
            .iter()
            .map(|v| format!("`{v}`"))
            .collect::<Vec<_>>()
            .join(" \\| ");
    }
    for part in ["oneOf", "anyOf"] {
        if let Some(alts) = prop.get(part).and_then(Value::as_array) {
            let names: Vec<String> = alts
                .iter()
                .map(|a| match a.get("const") {
                    Some(c) => format!("`{c}`"),
                    None => type_of(a, root),
                })
                .filter(|t| t != "null")
                .collect();
            return names.join(" \\| ");
        }
    }
    match prop.get("type") {
        Some(Value::String(t)) => t.clone(),
        Some(Value::Array(ts)) => ts
            .iter()
            .filter_map(Value::as_str)
            .filter(|t| *t != "null")
            .collect::<Vec<_>>()
            .join(" \\| "),
        _ => "any".into(),
    }
}

fn params_table(schema: &Value) -> String {
    let mut props = Vec::new();
    properties(schema, schema, &mut props);
    if props.is_empty() {
        return "No parameters.\n".into();
    }
    let mut out = "| parameter | type | default | meaning |\n|---|---|---|---|\n".to_string();
    for (name, prop) in props {
        let default = match prop.get("default") {
            None | Some(Value::Null) => "—".to_string(),
            Some(Value::Number(n)) if n.is_f64() => {
                // Defaults such as 6 ft in metres print to the nanometre, not to f64's last bit.
                let v = n.as_f64().unwrap_or_default();
                format!("`{}`", (v * 1e9).round() / 1e9)
            }
            Some(v) => format!("`{v}`"),
        };
        let doc = prop
            .get("description")
            .or_else(|| resolve(prop, schema).get("description"))
            .and_then(Value::as_str)
            .unwrap_or("");
        out += &format!(
            "| `{name}` | {} | {default} | {} |\n",
            type_of(prop, schema),
            cell(doc)
        );
    }
    out
}

/// Text fit for one Markdown table cell.
fn cell(text: &str) -> String {
    text.split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .replace('|', "\\|")
}

/// `docs/topics.md`: the topic catalogue, with the roles that publish and subscribe to each
/// topic by default (from their ports).
pub(crate) fn topics_markdown(roles: &[RoleSpec]) -> String {
    let mut out = format!(
        "# Topics\n\n{GENERATED}\n\nWhat `reflex topic catalogue` prints: every topic reflex's own \
         roles use, its message type and limits, and the ports bound to it by default. The \
         iceoryx2 service is `reflex/<domain>/<topic>`. A running graph's own table (remapped \
         names and its exec nodes' types included) is `topics.json` in its run directory, and \
         `reflex topic list` shows it live. The actuation path's three topics (`learner/command`, \
         `actuator/command`, `actuator/applied`) carry the world's own command type, so they \
         have one row per world.\n\n\
         | topic | type | bytes | publishers | subscribers | limits |\n|---|---|---|---|---|---|\n"
    );
    for e in reflex_runtime::catalogue::of_roles(roles) {
        let name = e.spec.name;
        let ends = |dir: Direction| {
            let mut v: Vec<String> = Vec::new();
            for r in roles {
                for p in (r.ports)() {
                    let who = format!("`{}`", r.name);
                    let here =
                        p.default_topic() == name && p.message.type_name == e.message.type_name;
                    if p.direction == dir && here && !v.contains(&who) {
                        v.push(who);
                    }
                }
            }
            if v.is_empty() {
                "—".to_string()
            } else {
                v.join(", ")
            }
        };
        let s = &e.spec;
        let limits = format!(
            "{} pub, {} sub, buffer {}, history {}{}",
            s.max_publishers,
            s.max_subscribers,
            s.subscriber_buffer,
            s.history,
            if s.lossless { ", **lossless**" } else { "" }
        );
        out += &format!(
            "| `{name}` | `{}` | {} | {} | {} | {limits} |\n",
            e.message.type_name,
            e.message.size,
            ends(Direction::Output),
            ends(Direction::Input),
        );
    }
    out += "\n`graph/control` is published by the launcher, `graph/status` by every node's \
            framework loop, `safety/estop` by `reflex estop`: none of them is a role's port.\n";
    out
}
