//! The docs that code can generate are generated: `docs/roles.md` is `reflex roles
//! --markdown`, `docs/topics.md` is `reflex topic catalogue`. And every relative link of the
//! README and `docs/` leads to a file that exists.

mod common;

use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn assert_generated(file: &str, args: &[&str]) {
    let o = common::reflex().args(args).output().unwrap();
    assert!(o.status.success(), "{}", common::stderr(&o));
    let committed = std::fs::read_to_string(repo().join(file)).unwrap_or_default();
    assert!(
        String::from_utf8_lossy(&o.stdout) == committed,
        "{file} is out of date: regenerate it with\n  reflex {} > {file}",
        args.join(" ")
    );
}

#[test]
fn the_roles_reference_is_what_reflex_roles_markdown_prints() {
    assert_generated("docs/roles.md", &["roles", "--markdown"]);
}

/// `reflex roles` names, per role, the worlds it has a variant for; a world-free variant
/// (the generic recorder) serves any other world.
#[test]
fn reflex_roles_lists_each_role_once_with_its_worlds() {
    let o = common::reflex().arg("roles").output().unwrap();
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    let line = |role: &str| {
        let lines: Vec<&str> = text
            .lines()
            .filter(|l| l.split_whitespace().next() == Some(role))
            .collect();
        assert_eq!(lines.len(), 1, "{role}: {text}");
        lines[0].to_string()
    };
    assert!(line("dqn-learner").ends_with("[turtlebot]"), "{text}");
    assert!(
        line("recorder").ends_with("[trailer, nav, turtlebot, any other world]"),
        "{text}"
    );
    // The actuation path's roles take each world's command type.
    for role in ["actuator-bridge", "safety-supervisor", "chaos-learner"] {
        assert!(line(role).ends_with("[trailer, nav, turtlebot]"), "{text}");
    }
}

#[test]
fn the_topic_catalogue_is_what_reflex_topic_catalogue_prints() {
    assert_generated("docs/topics.md", &["topic", "catalogue"]);
}

/// `](target)` links of a Markdown text, without anchors; web links left out.
fn relative_links(text: &str) -> Vec<String> {
    text.split("](")
        .skip(1)
        .filter_map(|rest| rest.split(')').next())
        .map(|t| t.split('#').next().unwrap_or("").to_string())
        .filter(|t| !t.is_empty() && !t.contains("://"))
        .collect()
}

#[test]
fn every_relative_link_of_the_docs_leads_to_a_file() {
    let mut files = vec![repo().join("README.md")];
    for e in std::fs::read_dir(repo().join("docs")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            files.push(p);
        }
    }
    let mut broken = Vec::new();
    let mut checked = 0;
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let dir = f.parent().unwrap_or(Path::new("."));
        for link in relative_links(&text) {
            checked += 1;
            if !dir.join(&link).exists() {
                broken.push(format!("{}: {link}", f.display()));
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
    // The README alone links to a dozen pages: a parser that found none is broken.
    assert!(checked > 20, "only {checked} links found");
}

/// The rows of `docs/safety.md`'s table of each world's controls for command type `C`.
fn control_rows<C: reflex_runtime::actuation::Actuation>(world: &str, short: &str) -> Vec<String> {
    C::CONTROLS
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let drive = if i == C::DRIVE { "yes" } else { "" };
            format!(
                "| {world} | `{short}` | `{}` | {} | {} |{}|",
                c.name,
                c.unit,
                format!("{:.4}", c.limit)
                    .trim_end_matches('0')
                    .trim_end_matches('.'),
                if drive.is_empty() {
                    " ".into()
                } else {
                    format!(" {drive} ")
                }
            )
        })
        .collect()
}

#[test]
fn the_safety_docs_list_every_worlds_controls_as_declared() {
    let text = std::fs::read_to_string(repo().join("docs/safety.md")).unwrap();
    // A row's bound is followed by a note in parentheses; compare up to it.
    let rows: Vec<String> = text
        .lines()
        .filter(|l| {
            l.starts_with("| trailer |")
                || l.starts_with("| nav |")
                || l.starts_with("| turtlebot |")
        })
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            let bound = cells[5].split(' ').next().unwrap_or("");
            format!(
                "| {} | {} | {} | {} | {} |{}|",
                cells[1],
                cells[2],
                cells[3],
                cells[4],
                bound,
                if cells[6].is_empty() {
                    " ".to_string()
                } else {
                    format!(" {} ", cells[6])
                }
            )
        })
        .collect();
    let want: Vec<String> = [
        control_rows::<reflex_trailer::TrailerCommand>("trailer", "TrailerCommand"),
        control_rows::<reflex_nav::NavCommand>("nav", "NavCommand"),
        control_rows::<reflex_turtlebot::TurtleCommand>("turtlebot", "TurtleCommand"),
    ]
    .concat();
    assert_eq!(
        rows, want,
        "docs/safety.md's table of controls is out of date"
    );
}
