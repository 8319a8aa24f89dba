//! Experiment options, output files and the Markdown report.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};

use reflex_learners::HougenConfig;
use reflex_learners::td_lambda::TdControlConfig;
use reflex_nav::world::NavConfig;
use reflex_trailer::TrailerConfig;

use crate::parallel::default_threads;
use crate::plot::PlotError;

/// Knobs every experiment shares. The defaults are the papers' sizes.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentOptions {
    /// Independent runs per curve (the papers: 100), and trained copies for Table 1.
    pub runs: usize,
    /// Trials per run (the papers: 500).
    pub trials: usize,
    /// Test episodes per frozen copy and distribution (Table 1).
    pub episodes: usize,
    /// Base seed of the navigation and DQN experiments; every run derives its own streams
    /// from it.
    pub seed: u64,
    /// Base seeds of the trailer experiments: each repeats the papers' protocol (`runs`
    /// runs) once per seed, and the report gives the mean ± sd over seeds. The default,
    /// [`crate::paper::REPORTING_SEEDS`], was never used to tune anything.
    pub trailer_seeds: Vec<u64>,
    /// The TurtleBot3 stages `turtlebot-stages` trains (1–4, all by default).
    pub turtle_stages: Vec<usize>,
    /// Worker threads.
    pub threads: usize,
    /// No progress bars.
    pub quiet: bool,
    /// Learner parameters set on top of every experiment's base learner config
    /// (`--learner-param key=value`). Experiments that compare variants or sizes (cases,
    /// partitions) and the inputs a world needs still set those themselves.
    pub learner_params: toml::Table,
    /// World parameters set on top of every experiment's base world
    /// (`--world-param key=value`); the start distribution an experiment compares still
    /// wins.
    pub world_params: toml::Table,
}

/// `base` with `overrides` merged in, through serde so unknown keys and bad types are
/// named.
fn merged<T: serde::Serialize + serde::de::DeserializeOwned>(
    base: &T,
    overrides: &toml::Table,
) -> Result<T, String> {
    let mut table = toml::Table::try_from(base).map_err(|e| e.to_string())?;
    for (k, v) in overrides {
        table.insert(k.clone(), v.clone());
    }
    reflex_runtime::role::parse_params(&table)
}

impl Default for ExperimentOptions {
    fn default() -> Self {
        Self {
            runs: 100,
            trials: 500,
            episodes: 1000,
            seed: 1,
            trailer_seeds: crate::paper::REPORTING_SEEDS.to_vec(),
            turtle_stages: vec![1, 2, 3, 4],
            threads: default_threads(),
            quiet: false,
            learner_params: toml::Table::new(),
            world_params: toml::Table::new(),
        }
    }
}

impl ExperimentOptions {
    /// Checks the sizes and the trailer parameters; the error names the option.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        self.validate_sizes()?;
        self.validate_trailer()
    }

    /// Checks the sizes; the error names the option.
    pub fn validate_sizes(&self) -> Result<(), ExperimentError> {
        for (name, v) in [
            ("runs", self.runs),
            ("trials", self.trials),
            ("episodes", self.episodes),
            ("threads", self.threads),
        ] {
            if v == 0 {
                return Err(ExperimentError::Option(format!(
                    "--{name} must be at least 1"
                )));
            }
        }
        if self.trailer_seeds.is_empty() {
            return Err(ExperimentError::Option(
                "--seeds must name at least one seed".into(),
            ));
        }
        if self.turtle_stages.is_empty() {
            return Err(ExperimentError::Option(
                "--stages must name at least one stage".into(),
            ));
        }
        Ok(())
    }

    /// Checks `--learner-param`/`--world-param` against the navigation experiments' types.
    pub fn validate_nav(&self) -> Result<(), ExperimentError> {
        self.nav_learner(TdControlConfig::default())?;
        self.nav_world(NavConfig::default())?
            .resolve_obstacles()
            .map_err(|e| ExperimentError::Option(format!("--world-param: {e}")))?;
        Ok(())
    }

    /// `base` with the `--learner-param` overrides, for the navigation experiments.
    pub fn nav_learner(&self, base: TdControlConfig) -> Result<TdControlConfig, ExperimentError> {
        merged(&base, &self.learner_params)
            .and_then(|c: TdControlConfig| c.validate().map(|_| c))
            .map_err(|e| ExperimentError::Option(format!("--learner-param: {e}")))
    }

    /// `base` with the `--world-param` overrides, for the navigation experiments.
    pub fn nav_world(&self, base: NavConfig) -> Result<NavConfig, ExperimentError> {
        merged(&base, &self.world_params)
            .map_err(|e| ExperimentError::Option(format!("--world-param: {e}")))
    }

    /// Checks `--learner-param`/`--world-param` against the trailer experiments' types.
    pub fn validate_trailer(&self) -> Result<(), ExperimentError> {
        let learner = merged(&HougenConfig::default(), &self.learner_params)
            .and_then(|c| c.validate().map(|_| c))
            .map_err(|e| ExperimentError::Option(format!("--learner-param: {e}")))?;
        let world = merged(&TrailerConfig::default(), &self.world_params)
            .and_then(|c| c.validate().map_err(|e| e.to_string()).map(|_| c))
            .map_err(|e| ExperimentError::Option(format!("--world-param: {e}")))?;
        if world.input_count() != learner.inputs {
            return Err(ExperimentError::Option(format!(
                "--world-param trailers = {} needs --learner-param inputs = {}",
                world.trailers,
                world.input_count()
            )));
        }
        Ok(())
    }

    /// `base` with the `--learner-param` overrides.
    pub fn learner(&self, base: HougenConfig) -> Result<HougenConfig, ExperimentError> {
        merged(&base, &self.learner_params)
            .map_err(|e| ExperimentError::Option(format!("--learner-param: {e}")))
    }

    /// `base` with the `--world-param` overrides.
    pub fn world(&self, base: TrailerConfig) -> Result<TrailerConfig, ExperimentError> {
        merged(&base, &self.world_params)
            .map_err(|e| ExperimentError::Option(format!("--world-param: {e}")))
    }

    /// A DQN learner with `--learner-param` overrides.
    pub fn dqn_learner(
        &self,
        base: reflex_learners::dqn_node::DqnNodeConfig,
    ) -> Result<reflex_learners::dqn_node::DqnNodeConfig, ExperimentError> {
        use reflex_learners::dqn_node::DqnNodeConfig;
        use reflex_runtime::role::Params;
        DqnNodeConfig::check_keys(&self.learner_params)
            .and_then(|_| merged(&base, &self.learner_params))
            .and_then(|c: DqnNodeConfig| Params::validate(&c).map(|_| c))
            .map_err(|e| ExperimentError::Option(format!("--learner-param: {e}")))
    }

    /// A TurtleBot3 world with `--world-param` overrides.
    pub fn turtle_world(
        &self,
        base: reflex_turtlebot::world::TurtleConfig,
    ) -> Result<reflex_turtlebot::world::TurtleConfig, ExperimentError> {
        merged(&base, &self.world_params)
            .map_err(|e| ExperimentError::Option(format!("--world-param: {e}")))
    }

    /// A progress bar over `len` jobs (hidden when quiet; indicatif draws nothing when
    /// stderr is not a terminal).
    pub fn progress(&self, len: usize, message: &str) -> ProgressBar {
        if self.quiet {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::new(len as u64);
        if let Ok(style) = ProgressStyle::with_template(
            "{msg:>28} [{bar:32}] {pos}/{len} runs, {elapsed} elapsed, eta {eta}",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(message.to_string());
        bar
    }
}

/// Why an experiment could not finish.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// An output file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A bad option.
    #[error("{0}")]
    Option(String),
}

/// One experiment's part of `report.md`.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// Heading.
    pub title: String,
    /// Markdown body.
    pub body: String,
}

/// Writes `text` to `dir/name`.
pub fn write_file(dir: &Path, name: &str, text: &str) -> Result<PathBuf, ExperimentError> {
    let path = dir.join(name);
    std::fs::write(&path, text).map_err(|source| ExperimentError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// The mean and sample standard deviation of `v` (0 for fewer than two values).
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

/// Rates over seeds as `"85.5% ± 1.2"` (mean ± sample sd, in points); one value alone
/// has no spread.
pub fn pct_spread(rates: &[f64]) -> String {
    let (mean, sd) = mean_sd(rates);
    if rates.len() < 2 {
        return pct(mean);
    }
    format!("{} ± {:.1}", pct(mean), 100.0 * sd)
}

/// Trial counts over seeds as `"99 ± 12"`, or with how many seeds never got there.
pub fn trials_spread(trials: &[Option<usize>]) -> String {
    let reached: Vec<f64> = trials.iter().flatten().map(|&t| t as f64).collect();
    let never = trials.len() - reached.len();
    if reached.is_empty() {
        return "never".into();
    }
    let (mean, sd) = mean_sd(&reached);
    let mut s = if reached.len() < 2 {
        format!("{mean:.0}")
    } else {
        format!("{mean:.0} ± {sd:.0}")
    };
    if never > 0 {
        s.push_str(&format!(" ({never} of {} never)", trials.len()));
    }
    s
}

/// A CSV file from a header and rows.
pub fn csv(header: &[&str], rows: impl IntoIterator<Item = Vec<String>>) -> String {
    let mut s = header.join(",");
    s.push('\n');
    for row in rows {
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

/// A Markdown table.
pub fn markdown_table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "| {} |", header.join(" | "));
    let _ = writeln!(
        s,
        "|{}|",
        header.iter().map(|_| "---").collect::<Vec<_>>().join("|")
    );
    for row in rows {
        let _ = writeln!(s, "| {} |", row.join(" | "));
    }
    s
}

/// `0.9365` → `"93.7%"`.
pub fn pct(rate: f64) -> String {
    format!("{:.1}%", 100.0 * rate)
}

/// The defaults a report lists: the parameters every experiment of that family started
/// from, after `--learner-param`/`--world-param`.
pub fn defaults(
    opts: &ExperimentOptions,
    trailer: bool,
    nav: bool,
) -> Result<Vec<(&'static str, String)>, ExperimentError> {
    let json = |v: Result<String, serde_json::Error>| v.unwrap_or_default();
    let mut d = Vec::new();
    if trailer {
        d.push((
            "Trailer learner defaults",
            json(serde_json::to_string(
                &opts.learner(HougenConfig::default())?,
            )),
        ));
        d.push((
            "Trailer world defaults",
            json(serde_json::to_string(
                &opts.world(TrailerConfig::default())?,
            )),
        ));
    }
    if nav {
        d.push((
            "Navigation learner defaults",
            json(serde_json::to_string(
                &opts.nav_learner(TdControlConfig::default())?,
            )),
        ));
        d.push((
            "Navigation world defaults",
            json(serde_json::to_string(
                &opts.nav_world(NavConfig::default())?,
            )),
        ));
    }
    Ok(d)
}

/// Puts the sections together into `report.md`, with how they were made.
pub fn write_report(
    dir: &Path,
    command: &str,
    opts: &ExperimentOptions,
    defaults: &[(&str, String)],
    sections: &[Section],
    elapsed_s: f64,
) -> Result<PathBuf, ExperimentError> {
    let mut s = String::new();
    let _ = writeln!(s, "# reflex: the papers' experiments\n");
    let _ = writeln!(
        s,
        "Command: `{command}`  \nRuns: {}, trials (episodes) per run: {}, test episodes: {}, seed: {}, trailer seeds: {:?}, threads: {}, wall time: {:.1} s  ",
        opts.runs,
        opts.trials,
        opts.episodes,
        opts.seed,
        opts.trailer_seeds,
        opts.threads,
        elapsed_s,
    );
    for (label, json) in defaults {
        let _ = writeln!(s, "{label}: `{json}`  ");
    }
    let _ = writeln!(s);
    for sec in sections {
        let _ = writeln!(s, "## {}\n\n{}", sec.title, sec.body);
    }
    write_file(dir, "report.md", &s)
}
