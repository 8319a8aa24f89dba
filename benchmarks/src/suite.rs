//! The hop suite: every transport, payload size and core placement in one run, with the
//! ratios the README quotes.

use std::process::Command;

use serde::Serialize;

use crate::hop::{BenchError, HopArgs, HopResult, Transport, run_driver};

/// How much to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SuiteOptions {
    /// A few sizes and iterations: seconds, for the test that keeps the suite alive.
    pub quick: bool,
}

/// Everything one `reflex bench hop` measured.
#[derive(Debug, Clone, Serialize)]
pub struct HopReport {
    /// The CPU model, from `/proc/cpuinfo`.
    pub cpu: String,
    /// Online CPUs.
    pub cores: usize,
    /// Whether this was the quick mode.
    pub quick: bool,
    /// Every measurement.
    pub results: Vec<HopResult>,
}

/// Payload sizes of the sweep.
pub fn sizes(quick: bool) -> Vec<usize> {
    if quick {
        vec![64, 16 << 10, 1 << 20]
    } else {
        vec![64, 1 << 10, 16 << 10, 256 << 10, 1 << 20, 4 << 20]
    }
}

/// The CPU model, from `/proc/cpuinfo`.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// Runs the suite. `peer(args, cpu)` builds the command that runs the peer side pinned to
/// `cpu` (the `reflex` binary re-executing itself).
pub fn run_hop_suite(
    opts: SuiteOptions,
    peer: impl Fn(&HopArgs, usize) -> Command,
    mut progress: impl FnMut(&HopResult),
) -> Result<HopReport, BenchError> {
    let cores = reflex_runtime::node::online_cpus();
    let mut placements = vec![("same-core", 0usize, 0usize)];
    if cores > 1 {
        placements.push(("cross-core", 0, 1));
    }
    let slice_iterations = if opts.quick { 100 } else { 1000 };
    let typed_iterations = if opts.quick { 200 } else { 5000 };
    let mut results = Vec::new();
    let mut run = 0u32;
    for &(placement, mine, theirs) in &placements {
        reflex_runtime::node::pin_to_cpus(&[mine])
            .map_err(|e| BenchError::Argument(format!("cannot pin to cpu {mine}: {e}")))?;
        let mut cases: Vec<(Transport, usize, usize)> = Vec::new();
        for &size in &sizes(opts.quick) {
            for t in [Transport::Iceoryx2, Transport::Iceoryx2Spin, Transport::Uds] {
                cases.push((t, size, slice_iterations));
            }
        }
        // Raw and reflex alternate, several times: the overhead ratio is the median of the
        // pairs, so a noisy moment on the VM hits both sides.
        let pairs = if opts.quick { 1 } else { 5 };
        for _ in 0..pairs {
            for t in [Transport::Iceoryx2Typed, Transport::Reflex] {
                cases.push((
                    t,
                    core::mem::size_of::<crate::hop::BenchSample>(),
                    typed_iterations,
                ));
            }
        }
        for (transport, size, iterations) in cases {
            run += 1;
            let args = HopArgs {
                transport,
                size,
                iterations,
                tag: format!("b{}x{run}", std::process::id()),
            };
            let r = run_driver(&args, placement, peer(&args, theirs))?;
            progress(&r);
            results.push(r);
        }
    }
    // Back on every CPU for whatever the caller does next.
    let all: Vec<usize> = (0..cores).collect();
    let _ = reflex_runtime::node::pin_to_cpus(&all);
    Ok(HopReport {
        cpu: cpu_model(),
        cores,
        quick: opts.quick,
        results,
    })
}

fn find<'a>(r: &'a HopReport, t: Transport, size: usize, placement: &str) -> Option<&'a HopResult> {
    r.results
        .iter()
        .find(|x| x.transport == t && x.size == size && x.placement == placement)
}

fn human(size: usize) -> String {
    match size {
        s if s >= 1 << 20 => format!("{} MiB", s >> 20),
        s if s >= 1 << 10 => format!("{} KiB", s >> 10),
        s => format!("{s} B"),
    }
}

/// The Markdown tables: latency by size for both transports, their ratio, and the
/// runtime's overhead ratio.
pub fn markdown(r: &HopReport) -> String {
    let mut out = format!(
        "CPU: {} ({} online cores){}\n\n",
        r.cpu,
        r.cores,
        if r.quick { ", quick mode" } else { "" }
    );
    let placements: Vec<&str> = {
        let mut p: Vec<&str> = r.results.iter().map(|x| x.placement.as_str()).collect();
        p.dedup();
        p
    };
    for placement in &placements {
        out.push_str(&format!(
            "**{placement}**, one-way latency in µs (p50 / p99 / max), half a ping-pong round trip:\n\n\
             | payload | iceoryx2, event wake-up | iceoryx2, yield-spin (`wait = \"spin\"`) | Unix socket (copies) | socket ÷ iceoryx2, p50 | socket ÷ iceoryx2 spin, p50 |\n|---|---|---|---|---|---|\n"
        ));
        let mut sizes: Vec<usize> = r
            .results
            .iter()
            .filter(|x| x.transport == Transport::Iceoryx2 && x.placement == *placement)
            .map(|x| x.size)
            .collect();
        sizes.dedup();
        for size in sizes {
            let (Some(i), Some(sp), Some(u)) = (
                find(r, Transport::Iceoryx2, size, placement),
                find(r, Transport::Iceoryx2Spin, size, placement),
                find(r, Transport::Uds, size, placement),
            ) else {
                continue;
            };
            let cell =
                |x: &HopResult| format!("{:.1} / {:.1} / {:.0}", x.p50_us, x.p99_us, x.max_us);
            out.push_str(&format!(
                "| {} | {} | {} | {} | {:.2} | {:.2} |\n",
                human(size),
                cell(i),
                cell(sp),
                cell(u),
                u.p50_us / i.p50_us,
                u.p50_us / sp.p50_us
            ));
        }
        let size = core::mem::size_of::<crate::hop::BenchSample>();
        let of = |t: Transport| -> Vec<&HopResult> {
            r.results
                .iter()
                .filter(|x| x.transport == t && x.size == size && x.placement == *placement)
                .collect()
        };
        let (raw, api) = (of(Transport::Iceoryx2Typed), of(Transport::Reflex));
        if !raw.is_empty() && raw.len() == api.len() {
            let mut ratios: Vec<f64> = raw
                .iter()
                .zip(&api)
                .map(|(a, b)| b.p50_us / a.p50_us)
                .collect();
            ratios.sort_by(f64::total_cmp);
            let median = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                crate::hop::quantile(v, 0.5)
            };
            let mut raw50: Vec<f64> = raw.iter().map(|x| x.p50_us).collect();
            let mut api50: Vec<f64> = api.iter().map(|x| x.p50_us).collect();
            let mut raw99: Vec<f64> = raw.iter().map(|x| x.p99_us).collect();
            let mut api99: Vec<f64> = api.iter().map(|x| x.p99_us).collect();
            out.push_str(&format!(
                "\nreflex topic API over raw iceoryx2 ({} sample, {} pairs of {} round trips, alternating): \
                 p50 {:.1} µs vs {:.1} µs (medians), ratio **{:.2}** (median of the pairs, range {:.2}–{:.2}; target ≤ 1.1); p99 {:.1} vs {:.1}.\n\n",
                human(size),
                raw.len(),
                api[0].iterations,
                median(&mut api50),
                median(&mut raw50),
                crate::hop::quantile(&ratios, 0.5),
                ratios[0],
                ratios[ratios.len() - 1],
                median(&mut api99),
                median(&mut raw99),
            ));
        }
    }
    out
}
