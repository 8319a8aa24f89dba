//! The graph's topology, checked before anything starts: every port of every node bound
//! to a topic (its default or its `remap`), every topic carrying one message type, every
//! input published by some node, and no topic with more publishers than it admits.

use std::collections::BTreeMap;
use std::ops::Range;

use reflex_message::{Described, MessageType};

use super::{GraphError, GraphFile, GraphTopic, Locator, NodeSpec, Resolution};
use crate::catalogue::CatalogueTopic;
use crate::ports::{Direction, PortDecl, bound_spec};
use crate::topic::TopicSpec;
use crate::topics;

/// One node's use of a topic.
#[derive(Debug, Clone)]
struct Use {
    node: String,
    /// `port state` or `publishes[0]`, for messages.
    what: String,
    type_name: String,
    message: MessageType,
    spec: TopicSpec,
    direction: Direction,
    span: Range<usize>,
    field: String,
}

/// Every topic the graph uses, by name.
type Uses = BTreeMap<String, Vec<Use>>;

/// Checks the topology of `file`, whose nodes have the roles `roles`; returns the
/// graph's topics.
pub(super) fn check(
    file: &GraphFile,
    nodes: &[Resolution],
    catalogue: &[CatalogueTopic],
    loc: &Locator,
) -> Result<Vec<GraphTopic>, GraphError> {
    let mut uses: Uses = BTreeMap::new();
    for (i, (node, r)) in file.nodes.iter().zip(nodes).enumerate() {
        match r {
            Resolution::Role(spec) => {
                port_uses(i, node, spec.name, &(spec.ports)(), loc, &mut uses)?
            }
            Resolution::Described(d) => port_uses(i, node, &d.role, &d.ports, loc, &mut uses)?,
            Resolution::Listed => {}
        }
    }
    // Exec nodes last: a topic whose type depends on the world takes the type the graph's
    // roles give it.
    for (i, (node, r)) in file.nodes.iter().zip(nodes).enumerate() {
        match r {
            Resolution::Listed => {
                let lists = [
                    (listed(&node.publishes), Direction::Output, "publishes"),
                    (listed(&node.subscribes), Direction::Input, "subscribes"),
                ];
                named_uses(i, node, lists, catalogue, loc, &mut uses)?;
            }
            Resolution::Role(spec) => {
                if let Some(from_params) = spec.topics_from_params {
                    let span = node.params.as_ref().map_or(node.name.span(), |p| p.span());
                    let named = from_params(&node.params())
                        .map_err(|why| loc.at(span.clone(), format!("nodes[{i}].params"), why))?;
                    let at = |v: Vec<String>| v.into_iter().map(|t| (t, span.clone())).collect();
                    let lists = [
                        (at(named.publishes), Direction::Output, "params.import"),
                        (at(named.subscribes), Direction::Input, "params.export"),
                    ];
                    named_uses(i, node, lists, catalogue, loc, &mut uses)?;
                }
            }
            Resolution::Described(_) => {}
        }
    }
    check_types(&uses, loc)?;
    check_publishers(&uses, loc)?;
    Ok(table(file, &uses))
}

/// The topics the graph uses, with the launcher's own (every node reports on
/// `graph/status` and follows `graph/control`).
fn table(file: &GraphFile, uses: &Uses) -> Vec<GraphTopic> {
    let names = || {
        file.nodes
            .iter()
            .map(|n| n.name().to_string())
            .collect::<Vec<_>>()
    };
    let mut out = vec![
        GraphTopic {
            name: topics::GRAPH_CONTROL.name().into(),
            spec: topics::GRAPH_CONTROL.spec,
            message: crate::samples::GraphControl::message_type().clone(),
            publishers: vec!["launcher".into()],
            subscribers: names(),
            link: Vec::new(),
        },
        GraphTopic {
            name: topics::GRAPH_STATUS.name().into(),
            spec: topics::GRAPH_STATUS.spec,
            message: crate::samples::NodeStatus::message_type().clone(),
            publishers: names(),
            subscribers: vec!["launcher".into()],
            link: Vec::new(),
        },
    ];
    for (name, list) in uses {
        let by = |d: Direction| -> Vec<String> {
            let mut v: Vec<String> = list
                .iter()
                .filter(|u| u.direction == d)
                .map(|u| u.node.clone())
                .collect();
            v.dedup();
            v
        };
        let mut publishers = by(Direction::Output);
        if publishers.is_empty() && topics::OPERATOR_PUBLISHES.contains(&name.as_str()) {
            publishers.push("operator".into());
        }
        let declared = declaring(name, list);
        let mut link: Vec<String> = Vec::new();
        for (key, direction) in [(".params.export[", "export"), (".params.import[", "import")] {
            if list.iter().any(|u| u.field.contains(key)) {
                link.push(direction.into());
            }
        }
        out.push(GraphTopic {
            name: name.clone(),
            spec: bound_spec(&declared.spec, Some(name), |_| None),
            message: declared.message.clone(),
            publishers,
            subscribers: by(Direction::Input),
            link,
        });
    }
    out
}

/// The use whose port declares `topic` (binds to it by default), which gives the topic's
/// type and limits; else the first.
fn declaring<'a>(topic: &str, list: &'a [Use]) -> &'a Use {
    list.iter()
        .find(|u| u.spec.name == topic)
        .unwrap_or(&list[0])
}

fn describe_ports(decls: &[PortDecl]) -> String {
    if decls.is_empty() {
        return "it has none".into();
    }
    let ports: Vec<String> = decls
        .iter()
        .map(|d| {
            format!(
                "{} ({}, {}, default {})",
                d.name,
                match d.direction {
                    Direction::Input => "input",
                    Direction::Output => "output",
                },
                d.type_name(),
                d.default_topic()
            )
        })
        .collect();
    format!("its ports: {}", ports.join("; "))
}

fn port_uses(
    i: usize,
    node: &NodeSpec,
    role: &str,
    decls: &[PortDecl],
    loc: &Locator,
    uses: &mut Uses,
) -> Result<(), GraphError> {
    for (port, topic) in &node.remap {
        if !decls.iter().any(|d| d.name == *port) {
            return Err(loc.at(
                topic.span(),
                format!("nodes[{i}].remap.{port}"),
                format!(
                    "node {:?} (role {role}) has no port {port:?}; {}",
                    node.name(),
                    describe_ports(decls)
                ),
            ));
        }
        if topic.get_ref().is_empty() || topic.get_ref().contains(char::is_whitespace) {
            return Err(loc.at(
                topic.span(),
                format!("nodes[{i}].remap.{port}"),
                format!("{:?} is not a topic name", topic.get_ref()),
            ));
        }
    }
    let role_span = node.role.as_ref().map_or(0..0, |r| r.span());
    for d in decls {
        let (topic, span, field) = match node.remap.get(&d.name) {
            Some(t) => (
                t.get_ref().clone(),
                t.span(),
                format!("nodes[{i}].remap.{}", d.name),
            ),
            None => (
                d.default_topic().to_string(),
                role_span.clone(),
                format!("nodes[{i}].role"),
            ),
        };
        uses.entry(topic).or_default().push(Use {
            node: node.name().to_string(),
            what: format!("port {}", d.name),
            type_name: d.type_name().to_string(),
            message: d.message.clone(),
            spec: d.spec,
            direction: d.direction,
            span,
            field,
        });
    }
    Ok(())
}

/// Topics a node names, where, in which direction, and under which key.
type NamedList<'a> = (Vec<(String, Range<usize>)>, Direction, &'a str);

fn listed(list: &[toml::Spanned<String>]) -> Vec<(String, Range<usize>)> {
    list.iter()
        .map(|t| (t.get_ref().clone(), t.span()))
        .collect()
}

/// The uses of topics a node names (an exec node's `publishes`/`subscribes`, a link's
/// params), typed by the catalogue and the graph's roles.
fn named_uses(
    i: usize,
    node: &NodeSpec,
    lists: [NamedList<'_>; 2],
    catalogue: &[CatalogueTopic],
    loc: &Locator,
    uses: &mut Uses,
) -> Result<(), GraphError> {
    for (list, direction, key) in lists {
        for (j, (name, span)) in list.into_iter().enumerate() {
            let field = format!("nodes[{i}].{key}[{j}]");
            let entry = exec_topic(&name, catalogue, uses)
                .map_err(|why| loc.at(span.clone(), field.clone(), why))?;
            uses.entry(name).or_default().push(Use {
                node: node.name().to_string(),
                what: format!("{key}[{j}]"),
                type_name: entry.message.type_name.clone(),
                message: entry.message.clone(),
                spec: entry.spec,
                direction,
                span,
                field,
            });
        }
    }
    Ok(())
}

/// The catalogue entry an exec node's topic `name` is: the only one of that name, or, for
/// a name that carries several types (the actuation path's), the one the graph's roles
/// use.
fn exec_topic<'a>(
    name: &str,
    catalogue: &'a [CatalogueTopic],
    uses: &Uses,
) -> Result<&'a CatalogueTopic, String> {
    let named: Vec<&CatalogueTopic> = catalogue.iter().filter(|c| c.spec.name == name).collect();
    let types = || {
        let t: Vec<&str> = named.iter().map(|c| c.message.type_name.as_str()).collect();
        t.join(", ")
    };
    match named.as_slice() {
        [] => {
            let mut names: Vec<&str> = Vec::new();
            for c in catalogue {
                if !names.contains(&c.spec.name) {
                    names.push(c.spec.name);
                }
            }
            Err(format!(
                "unknown topic {name:?}; an exec node's topics are catalogue topics: {}",
                names.join(", ")
            ))
        }
        [one] => Ok(one),
        _ => {
            let used = uses.get(name).and_then(|l| l.first());
            named
                .iter()
                .find(|c| used.is_some_and(|u| u.type_name == c.message.type_name))
                .copied()
                .ok_or_else(|| {
                    format!(
                        "topic {name:?} carries the world's type ({}), and no role of this graph uses it to say which",
                        types()
                    )
                })
        }
    }
}

/// One message type per topic: the catalogue's, if the topic is in it, else the first
/// user's.
fn check_types(uses: &Uses, loc: &Locator) -> Result<(), GraphError> {
    for (topic, list) in uses {
        let (want, by) = match topics::entry(topic) {
            Some(e) => (
                e.message_type().type_name.clone(),
                "the catalogue".to_string(),
            ),
            None => {
                let d = declaring(topic, list);
                (d.type_name.clone(), format!("node {:?} {}", d.node, d.what))
            }
        };
        if let Some(u) = list.iter().find(|u| u.type_name != want) {
            return Err(loc.at(
                u.span.clone(),
                u.field.clone(),
                format!(
                    "node {:?} {} carries {}, but topic {topic:?} carries {want} ({by}); bind the port to a topic of its type with `remap`",
                    u.node, u.what, u.type_name
                ),
            ));
        }
    }
    Ok(())
}

fn check_publishers(uses: &Uses, loc: &Locator) -> Result<(), GraphError> {
    for (topic, list) in uses {
        let publishers: Vec<&str> = list
            .iter()
            .filter(|u| u.direction == Direction::Output)
            .map(|u| u.node.as_str())
            .collect();
        let from_outside = topics::LAUNCHER_PUBLISHES.contains(&topic.as_str())
            || topics::OPERATOR_PUBLISHES.contains(&topic.as_str());
        if publishers.is_empty() && !from_outside {
            let u = list
                .iter()
                .find(|u| u.direction == Direction::Input)
                .expect("a topic with no publisher has a subscriber");
            return Err(loc.at(
                u.span.clone(),
                u.field.clone(),
                format!(
                    "node {:?} {} subscribes to topic {topic:?}, which no node in the graph publishes",
                    u.node, u.what
                ),
            ));
        }
        let max = Some(
            topics::spec(topic).map_or(declaring(topic, list).spec.max_publishers, |s| {
                s.max_publishers
            }),
        );
        if let Some(max) = max.filter(|m| publishers.len() > *m) {
            return Err(loc.nowhere(
                "nodes",
                format!(
                    "topic {topic:?} admits {max} publisher(s) but {} nodes publish it: {}",
                    publishers.len(),
                    publishers.join(", ")
                ),
            ));
        }
    }
    Ok(())
}
