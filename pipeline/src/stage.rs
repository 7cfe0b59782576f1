//! The stage graph: what a stage declares, and the list of stages in run
//! order. The list drives the CLI (`pipeline run STAGE`), `status` and the
//! runner from one place.

use crate::case::Case;
use crate::error::Result;
use crate::params::Params;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What a stage gets to work with.
pub struct StageCtx<'a> {
    pub case: &'a Case,
    pub params: &'a Params,
    /// Committed output directory of each stage this one reads.
    pub inputs: BTreeMap<&'static str, PathBuf>,
    /// Empty temporary directory to write outputs into.
    pub out: &'a Path,
    /// Where long computations report how far they are.
    pub progress: &'a dyn stages::progress::Progress,
}

impl StageCtx<'_> {
    /// What the case was made from, for messages: the input file, quoted,
    /// or the built-in geometry.
    pub fn source(&self) -> String {
        self.case
            .config
            .input
            .as_ref()
            .map(|p| format!("`{}`", p.display()))
            .unwrap_or_else(|| "the built-in geometry".into())
    }

    pub fn input(&self, stage: &str, file: &str) -> Result<PathBuf> {
        self.inputs.get(stage).map(|d| d.join(file)).ok_or_else(|| {
            crate::error::Error::internal(format!("stage input `{stage}` not wired"))
        })
    }
}

/// What a stage returns besides its files.
pub struct StageOutput {
    /// Machine-readable report, stored in `stage.json`.
    pub report: serde_json::Value,
    /// One-line messages for the user (printed on stderr unless `-q`).
    pub notes: Vec<String>,
}

pub trait Stage: Sync {
    /// Name used everywhere: CLI, cache directory, log prefix.
    fn name(&self) -> &'static str;
    /// Bump when the same inputs would give different outputs.
    fn version(&self) -> u32;
    fn describe(&self) -> &'static str;
    /// Stages whose outputs this one reads.
    fn deps(&self) -> &'static [&'static str];
    /// Parameter sections this stage reads (hashed into its key).
    fn sections(&self, case: &Case) -> Vec<&'static str>;
    /// Extra key material (e.g. the input file's hash).
    fn extra_inputs(&self, _case: &Case) -> Result<BTreeMap<String, String>> {
        Ok(BTreeMap::new())
    }
    fn run(&self, ctx: &StageCtx) -> Result<StageOutput>;
    /// The files every result of this stage holds: a run that did not
    /// write one of them is a failure, never a result, and a record that
    /// does not list one of them does not verify.
    fn outputs(&self) -> Vec<&'static str> {
        crate::steps::artifacts::always_written_by(self.name())
    }
    /// Where the stage's result is also published, as a copy, in the case
    /// directory (None: nowhere). The copy is made again whenever it does
    /// not verify against the cached result.
    fn published_as(&self) -> Option<&'static str> {
        None
    }
    /// Publish the cached result `entry` as `<case>/<published_as>`
    /// atomically; returns that directory.
    fn publish(
        &self,
        _case_dir: &std::path::Path,
        _entry: &std::path::Path,
    ) -> Result<std::path::PathBuf> {
        Err(crate::error::Error::internal(format!(
            "stage {} publishes nothing",
            self.name()
        )))
    }
}

/// Every stage, in an order where dependencies come first (listed with
/// the adapters, in `steps/mod.rs`).
pub use crate::steps::STAGES;

pub fn find(name: &str) -> Option<&'static dyn Stage> {
    STAGES.iter().copied().find(|s| s.name() == name)
}

pub fn names() -> Vec<&'static str> {
    STAGES.iter().map(|s| s.name()).collect()
}

/// `name` and every stage that (transitively) depends on it, in run order.
pub fn downstream_of(name: &str) -> Vec<&'static str> {
    let mut set = vec![name];
    for s in STAGES {
        if s.deps().iter().any(|d| set.contains(d)) && !set.contains(&s.name()) {
            set.push(s.name());
        }
    }
    STAGES
        .iter()
        .map(|s| s.name())
        .filter(|n| set.contains(n))
        .collect()
}
