//! Progress shown while the graph runs: a bar on a terminal, a plain line every 2 s
//! otherwise.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Progress shown while the graph runs: a bar on a terminal, plain lines otherwise.
pub(super) struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    last_line: Instant,
    last_tick: u64,
    last_tick_at: Instant,
    ticks_per_s: f64,
}

impl Progress {
    pub fn new(total_trials: Option<u32>, quiet: bool) -> Self {
        let bar = if !quiet && std::io::stderr().is_terminal() {
            let bar = match total_trials {
                Some(n) => indicatif::ProgressBar::new(n as u64),
                None => indicatif::ProgressBar::new_spinner(),
            };
            let style = indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} trials  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
            bar.set_style(style);
            Some(bar)
        } else {
            None
        };
        Self {
            bar,
            quiet,
            last_line: Instant::now(),
            last_tick: 0,
            last_tick_at: Instant::now(),
            ticks_per_s: 0.0,
        }
    }

    pub fn update(&mut self, trials: u32, total: Option<u32>, successes: u32, tick: u64) {
        let now = Instant::now();
        let dt = now.duration_since(self.last_tick_at).as_secs_f64();
        if dt >= 0.5 {
            self.ticks_per_s = (tick.saturating_sub(self.last_tick)) as f64 / dt;
            self.last_tick = tick;
            self.last_tick_at = now;
        }
        let rate = if trials > 0 {
            100.0 * successes as f64 / trials as f64
        } else {
            0.0
        };
        let msg = format!("success {rate:5.1}%  {:>8.0} ticks/s", self.ticks_per_s);
        if let Some(bar) = &self.bar {
            bar.set_position(trials as u64);
            bar.set_message(msg);
        } else if !self.quiet && now.duration_since(self.last_line) >= Duration::from_secs(2) {
            self.last_line = now;
            let of = total.map(|t| format!("/{t}")).unwrap_or_default();
            eprintln!("reflex: trials {trials}{of}  {msg}  tick {tick}");
        }
    }

    pub fn println(&self, line: &str) {
        if self.quiet {
            return;
        }
        match &self.bar {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
