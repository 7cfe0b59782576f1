//! `pipeline`: command line. Parses arguments, runs, prints errors for
//! people, exits 2 for bad input and 1 for failures of ours.

use clap::{Args, Parser, Subcommand, ValueEnum};
use gut_mesh::samples::{self, SampleParams, Shape};
use pipeline::case::{self, Case, CaseConfig};
use pipeline::error::{Error, Result};
use pipeline::params::{self, Params, BUILTIN_TEMPLATES};
use pipeline::runner::{self, StageRun};
use pipeline::stage;
use pipeline::ui::{self, Ui};
use serde_json::json;
use std::path::{Path, PathBuf};

const ABOUT: &str = "Turn a segmented intestine surface into a simulation-ready case.";

const EXAMPLES: &str = "\
Examples:
  pipeline make patient.stl --out patient.case
  pipeline make --template colon-healthy --out colon.case
  pipeline status patient.case
  pipeline run repair patient.case --set repair.smooth_iterations=20
  pipeline sample c-loop --out c.stl
  pipeline solve patient.case --physics ep --t-end 600
  pipeline export dolfinx patient.case && mpirun -n 4 python3 patient.dolfinx/solve_ep.py
  pipeline clean patient.case";

#[derive(Parser)]
#[command(name = "pipeline", version, about = ABOUT, after_help = EXAMPLES)]
struct Cli {
    /// No progress or notes on stderr (errors are still printed).
    #[arg(short, long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run every stage on a surface file (or a template's built-in geometry).
    #[command(after_help = "\
Examples:
  pipeline make patient.stl --out patient.case
  pipeline make scan.vtk --units mm --set repair.smooth_iterations=20
  pipeline make scan.vtk --until repair          # stop after repair
  pipeline make large_intestine.glb --part sigmoid_colon   # one segment of an atlas organ
  pipeline make --template colon-healthy --out colon.case --json

A second `make` with the same input and parameters recomputes nothing.
Input formats: STL (binary or ASCII; several `solid` blocks become groups),
legacy VTK POLYDATA, VTK XML .vtp, Wavefront OBJ, PLY (ASCII or binary), OFF (ASCII, as CGAL
writes it), glTF 2.0 (.glb, or .gltf with embedded buffers; metres; one named mesh per part).")]
    Make(MakeArgs),
    /// Rerun one stage and everything that depends on it.
    #[command(after_help = "\
Examples:
  pipeline run repair patient.case --set repair.smooth_iterations=20
  pipeline run ingest patient.case --set ingest.units=mm
  pipeline run repair patient.case --force

`--set` values are stored in the case, so `status` and later runs see them.")]
    Run(RunArgs),
    /// Show each stage: fresh, stale (and why) or missing.
    Status(StatusArgs),
    /// Delete a case's cache, stage results and bundle (the configuration and solver results/ stay).
    Clean(CleanArgs),
    /// Write an idealised lumen surface (colon, c-loop, u-loop, helix).
    #[command(after_help = "\
Examples:
  pipeline sample colon --out colon.stl
  pipeline sample u-loop --gap 0.6 --open --out u.stl
  pipeline sample helix --noise 0.02 --seed 3 --out helix.vtp
  pipeline sample colon --units mm --ascii --out colon_mm.stl")]
    Sample(SampleArgs),
    /// Validate a case bundle: manifest, file hashes, counts, groups, fibres.
    #[command(after_help = "\
Examples:
  pipeline check colon.case            # the bundle of a case (colon.case/bundle)
  pipeline check colon.case/bundle
  pipeline check shared/bundle --json  # machine-readable report

Exit status 0 when the bundle is valid, 2 (with every problem listed) when not.")]
    Check(CheckArgs),
    /// Draw a bundle's preview pictures (PNG) again, or at another size.
    #[command(after_help = "\
Examples:
  pipeline preview colon.case                       # colon.case/bundle/preview/*.png
  pipeline preview colon.case --width 2400 --out big/

Pictures: groups (outside, cut away, small groups seen through the wall),
centreline, fibres, s, epsilon_i, regions. Without --out they are drawn
into the bundle's own preview/ at the bundle's size, as case.json lists them.")]
    Preview(PreviewArgs),
    /// Run a physics on a case's bundle (electrophysiology: --physics ep).
    #[command(after_help = "\
Examples:
  pipeline solve colon.case --physics ep --t-end 1000 --dt 0.1 --output-every 1
  pipeline solve colon.case --t-end 200 --no-frames           # probes, maps, summary only
  pipeline solve colon.case --frames-every 1                  # a frame every second
  pipeline solve colon.case --set ep.d_i=0.08 --results d_i_x2/
  pipeline solve colon.case --t-end 600 --checkpoint-every 100  # states in results/ep/checkpoints/
  pipeline solve colon.case --from colon.case/results/ep --t-start 500 --t-end 700 --results ep700
  pipeline solve colon.case --physics mech --pressure 1.0     # passive inflation, kPa
  pipeline solve colon.case --physics em --from colon.case/results/ep --t-start 600 --t-end 612

Results in colon.case/results/ep/ (or --results): ep.pvd + frames/*.vtu (u_s,
v_s, u_i, v_i; every 10 s unless --frames-every), probes.csv (every
--output-every), frequency.csv, summary.json, us_map.png. The same
bundle with the same parameters and options reuses the results. Ctrl-C stops
and keeps what was computed (summary.json says complete: false).

--physics mech: results in colon.case/results/mech/: mech.pvd + frames (u, p,
J, sigma_c per load step), probes.csv (per step: p_i, p and radial
displacement at every probe), summary.json (Newton iterations, seconds,
max |u|, J range, p per region).

--physics em: an EP step, then Newton on the active-strain mechanics, from an
EP checkpoint (--from, --t-start; without one the EP runs from rest to
--t-start first). Results in colon.case/results/em/: em.pvd + frames (u, p,
u_s, gamma, J, sigma_c), probes.csv (t × probe: p_i, p, radial displacement,
u_s), manometry.png (space–time maps of p_i and p), summary.json.")]
    Solve(SolveArgs),
    /// Write scripts that run a case on another engine (dolfinx with MPI).
    #[command(after_help = "\
Examples:
  pipeline export dolfinx colon.case                         # scripts in colon.dolfinx/
  pipeline export dolfinx colon.case --out runs/colon.dolfinx
  mpirun -n 4 python3 colon.dolfinx/solve_ep.py --t-end 1000
  pipeline compare colon.case/results/ep colon.dolfinx/results/ep")]
    Export {
        #[command(subcommand)]
        what: ExportCmd,
    },
    /// Compare two EP results directories probe by probe (ours, dolfinx's, or two runs).
    #[command(after_help = "\
Examples:
  pipeline compare colon.case/results/ep colon.dolfinx/results/ep
  pipeline compare run1/ run2/ --json > diff.json

Per probe: the frequency over the last 60 s (from the upstroke crossings of
u_s = 0.5), the first wave's arrival, their relative differences, and the
largest |u_s difference| at the output times both have; then entrainment
(1 % and 0.1 % spread) and the conduction velocity of each. Both sides are
analysed by the same code, from their summary.json and probes.csv.")]
    Compare(CompareArgs),
    /// List the case templates, or print one resolved.
    Templates {
        #[command(subcommand)]
        what: Option<TemplatesCmd>,
    },
}

#[derive(Subcommand)]
enum ExportCmd {
    /// dolfinx (FEniCSx) scripts that run the case from its bundle on any number of MPI ranks.
    Dolfinx(ExportDolfinxArgs),
}

#[derive(Args)]
struct ExportDolfinxArgs {
    /// A case directory, or a bundle directory.
    case: PathBuf,
    /// Where to write the scripts [default: <case>.dolfinx beside the case].
    #[arg(short, long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Overwrite scripts there that were changed since they were exported.
    #[arg(long)]
    force: bool,
}

#[derive(Args)]
struct CompareArgs {
    /// The first EP results directory (e.g. colon.case/results/ep).
    a: PathBuf,
    /// The second.
    b: PathBuf,
    /// Print the comparison as JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
enum TemplatesCmd {
    /// One line per template.
    List,
    /// The template's fully resolved parameters as TOML.
    Show { name: String },
}

#[derive(Args)]
struct CommonRun {
    /// Override a parameter: `section.key=value` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Print one JSON document on stdout: {"case", "stages": [{name, key, cached, seconds, dir}]}.
    #[arg(long)]
    json: bool,
    /// Fail at once if another run holds the case, instead of waiting.
    #[arg(long)]
    no_wait: bool,
    /// The gmsh program to mesh with [default: $PIPELINE_GMSH, else `gmsh` on PATH].
    #[arg(long, value_name = "PATH")]
    gmsh: Option<PathBuf>,
}

#[derive(Args)]
struct MakeArgs {
    /// Surface file (STL, VTK, VTP, OBJ, PLY, OFF). Omit to use the template's geometry.
    input: Option<PathBuf>,
    /// Case directory to create or update [default: INPUT's name + .case].
    #[arg(short, long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Case template: a built-in name (see `pipeline templates`) or a .toml file.
    #[arg(short, long)]
    template: Option<String>,
    /// Units of the input file [default: the template's, else inferred from the tube radius].
    #[arg(long, value_parser = ["mm", "cm", "m"])]
    units: Option<String>,
    /// One named part of a multi-part file (a glTF's mesh, an OBJ's group): the segment to build.
    #[arg(long, value_name = "NAME")]
    part: Option<String>,
    /// Stop after this stage (and what it needs).
    #[arg(long, value_name = "STAGE", value_parser = clap::builder::PossibleValuesParser::new(stage::names()))]
    until: Option<String>,
    #[command(flatten)]
    common: CommonRun,
}

#[derive(Args)]
struct RunArgs {
    /// Stage to rerun (with its dependants).
    #[arg(value_parser = clap::builder::PossibleValuesParser::new(stage::names()))]
    stage: String,
    /// Case directory.
    dir: PathBuf,
    /// Recompute the stage even if a cached result exists.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    common: CommonRun,
}

/// The physics `solve` runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Physics {
    Ep,
    Mech,
    Em,
}

impl Physics {
    fn name(self) -> &'static str {
        match self {
            Physics::Ep => "ep",
            Physics::Mech => "mech",
            Physics::Em => "em",
        }
    }
}

/// `--factor`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Factor {
    Single,
    Double,
}

/// `--mass`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum MassArg {
    Lumped,
    Consistent,
}

impl MassArg {
    fn mass(self) -> gut_solver::ep::Mass {
        match self {
            MassArg::Lumped => gut_solver::ep::Mass::Lumped,
            MassArg::Consistent => gut_solver::ep::Mass::Consistent,
        }
    }
}

/// `--thinned`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ThinnedArg {
    AsBuilt,
    Membrane,
}

impl ThinnedArg {
    fn thinned(self) -> gut_solver::mech::case::Thinned {
        match self {
            ThinnedArg::AsBuilt => gut_solver::mech::case::Thinned::AsBuilt,
            ThinnedArg::Membrane => gut_solver::mech::case::Thinned::Membrane,
        }
    }
}

/// `--gamma-at`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum GammaAt {
    Cells,
    Points,
}

#[derive(Args)]
struct SolveArgs {
    /// A case directory (its bundle/) or a bundle directory.
    dir: PathBuf,
    /// The physics to run.
    #[arg(long, value_enum, default_value_t = Physics::Ep)]
    physics: Physics,
    /// Luminal pressure, kPa: mech inflates the passive wall to it; em
    /// holds it constant [default: the bundle's `[lumen] pressure` (0 unless
    /// the template or `make --set lumen.pressure=…` set it); mech inflates
    /// to 1 when that is 0].
    #[arg(long, allow_negative_numbers = true, value_name = "KPA")]
    pressure: Option<f64>,
    /// mech: equal load steps up to --pressure (a step Newton cannot take
    /// is halved, up to four times).
    #[arg(
        help_heading = "Passive inflation (--physics mech)",
        long,
        default_value_t = 10,
        value_name = "N"
    )]
    load_steps: usize,
    /// mech: no Robin springs on the serosa (the wall held by its sliding
    /// ends alone).
    #[arg(help_heading = "Passive inflation (--physics mech)", long)]
    no_springs: bool,
    /// mech, em: pressure stabilisation, ζ = stab · h² / μ per cell (P1/P1).
    #[arg(
        help_heading = "Mechanics (mech and em)",
        long,
        allow_negative_numbers = true,
        default_value_t = 0.1
    )]
    stab: f64,
    /// mech, em: each cell's volumetric energy κ = bulk · μ, κ/4 (J² − 1 − 2 ln J)
    /// added to the strain energy. It vanishes where the wall keeps its
    /// volume; without it (0) the nodal pressures hold the volume only on
    /// average over each node's patch, and one cell can shrink while its
    /// neighbours swell (on a real wall at 1 kPa, J 0.56 at least; 0.82
    /// with the default).
    #[arg(help_heading = "Mechanics (mech and em)", long, allow_negative_numbers = true, default_value_t = gut_solver::mech::problem::DEFAULT_BULK, value_name = "RATIO")]
    bulk: f64,
    /// mech, em: the cells where thicken built the wall thinner than half
    /// its median (where the tube comes close to itself, or its lumen
    /// narrows to a pinch): `membrane` (the default), each such cell with
    /// the membrane stiffness of the median wall (μ and the fibres' k₁
    /// times the median over its thickness, at most 20), so that a place
    /// the geometry thinned does not carry the wall's hoop tension, or its
    /// contraction, in a fraction of the tissue's thickness; or
    /// `as-built`, the thinned cells as thin tissue. The summary says how
    /// many cells (`thinned_cells_membrane`).
    #[arg(help_heading = "Mechanics (mech and em)", long, value_enum, default_value_t = ThinnedArg::Membrane, value_name = "WALL")]
    thinned: ThinnedArg,
    /// Precision of the factorisations. ep (and em's EP steps): single
    /// solves each step's diffusion as a correction of the reaction's state
    /// through a single-precision Cholesky factor, its residual exact (within
    /// 1e-7 of double on the colon over 100 s, in three quarters of the
    /// time); double solves directly. mech, em: the tangent's LDLᵀ, the
    /// preconditioner of GMRES (whose result is double precision either way).
    #[arg(long, value_enum, default_value_t = Factor::Single)]
    factor: Factor,
    /// em: solve the mechanics after every N EP steps.
    #[arg(
        help_heading = "Electromechanics (--physics em)",
        long,
        default_value_t = 1,
        value_name = "N"
    )]
    mech_every: u64,
    /// em: ramp the activation up from 0 over this many seconds after
    /// --t-start.
    #[arg(
        help_heading = "Electromechanics (--physics em)",
        long,
        allow_negative_numbers = true,
        default_value_t = 1.0,
        value_name = "SECONDS"
    )]
    ramp: f64,
    /// em: the activation γ(u_s) as the reference prints it, with its jump
    /// at the threshold, instead of the smooth form.
    #[arg(help_heading = "Electromechanics (--physics em)", long)]
    literal_gamma: bool,
    /// em: where γ(u_s) is evaluated in each cell: `cells`, the mean of its
    /// four nodes' γ; `points`, γ of u_s interpolated at the four points
    /// of the degree-2 rule, the elastic stress averaged over them
    /// (closer to the reference's quadrature; four times the stress
    /// evaluations) [default: cells].
    #[arg(
        help_heading = "Electromechanics (--physics em)",
        long,
        value_enum,
        value_name = "WHERE"
    )]
    gamma_at: Option<GammaAt>,
    /// Simulated time, s [default: ep 1000; em --t-start + 12].
    #[arg(
        help_heading = "Time stepping (ep and em)",
        long,
        allow_negative_numbers = true
    )]
    t_end: Option<f64>,
    /// Time step, s.
    #[arg(
        help_heading = "Time stepping (ep and em)",
        long,
        allow_negative_numbers = true,
        default_value_t = 0.1
    )]
    dt: f64,
    /// Interval of the probe samples, s [default: ep 1; em 0.2].
    #[arg(
        help_heading = "Time stepping (ep and em)",
        long,
        allow_negative_numbers = true
    )]
    output_every: Option<f64>,
    /// Mass matrix of the time derivative. Consistent by default: on the
    /// colon its conduction velocity moves 2 % from a 0.8 cm to a 0.3 cm
    /// mesh, the lumped one's 10 % (pipeline/benches/ep.sh).
    #[arg(help_heading = "Time stepping (ep and em)", long, value_enum, default_value_t = MassArg::Consistent)]
    mass: MassArg,
    /// Interval of the VTU frames, s (each frame of colon-healthy's default
    /// mesh is about 8 MB) [default: ep 10; em 2].
    #[arg(
        help_heading = "Time stepping (ep and em)",
        long,
        allow_negative_numbers = true,
        value_name = "SECONDS"
    )]
    frames_every: Option<f64>,
    /// Do not write VTU frames.
    #[arg(long)]
    no_frames: bool,
    /// ep: save the state every this many seconds, in the results'
    /// checkpoints/ (a restart from one gives the bits of an uninterrupted run).
    #[arg(
        help_heading = "Time stepping (ep and em)",
        long,
        allow_negative_numbers = true,
        value_name = "SECONDS"
    )]
    checkpoint_every: Option<f64>,
    /// Start from a checkpoint: its file, or a results directory with one at
    /// --t-start.
    #[arg(help_heading = "Time stepping (ep and em)", long, value_name = "PATH")]
    from: Option<PathBuf>,
    /// The time to start from (the checkpoint's), s.
    #[arg(
        help_heading = "Time stepping (ep and em)",
        long,
        allow_negative_numbers = true,
        value_name = "SECONDS"
    )]
    t_start: Option<f64>,
    /// Refuse a run of more time steps than this (--t-end / --dt); raise it
    /// to run a longer one on purpose.
    #[arg(help_heading = "Time stepping (ep and em)", long, default_value_t = pipeline::solve::MAX_STEPS, value_name = "N")]
    max_steps: u64,
    /// Results directory [default: <case>/results/<physics>].
    #[arg(long, value_name = "DIR")]
    results: Option<PathBuf>,
    /// Override a model parameter of the bundle: `ep.key=value` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct PreviewArgs {
    /// A bundle directory, or a case directory (its `bundle/`).
    dir: PathBuf,
    /// Where to write the PNG files [default: the bundle's preview/].
    #[arg(short, long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Image width in pixels (needs --out unless it is the bundle's own, 1200).
    #[arg(long, default_value_t = pipeline::steps::bundle::PREVIEW_WIDTH)]
    width: usize,
}

#[derive(Args)]
struct CheckArgs {
    /// A bundle directory, or a case directory (its `bundle/` is checked).
    dir: PathBuf,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct StatusArgs {
    dir: PathBuf,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct CleanArgs {
    dir: PathBuf,
    /// Also delete the case configuration, i.e. the whole case directory.
    #[arg(long)]
    all: bool,
}

#[derive(Args)]
struct SampleArgs {
    /// colon, c-loop, u-loop or helix.
    #[arg(value_parser = ["colon", "c-loop", "u-loop", "helix"])]
    shape: String,
    /// Output file: .stl (binary unless --ascii) or .vtp.
    #[arg(short, long)]
    out: PathBuf,
    /// Lumen radius, cm.
    #[arg(long)]
    radius: Option<f64>,
    /// Colon: length; u-loop: length of each limb (cm).
    #[arg(long)]
    length: Option<f64>,
    /// C-loop: radius of the arc; helix: radius of the helix (cm).
    #[arg(long)]
    bend_radius: Option<f64>,
    /// C-loop: angle swept (degrees).
    #[arg(long)]
    angle: Option<f64>,
    /// U-loop: distance between the limbs' lumen surfaces (cm).
    #[arg(long)]
    gap: Option<f64>,
    /// Helix: rise per turn (cm).
    #[arg(long)]
    pitch: Option<f64>,
    /// Helix: number of turns.
    #[arg(long)]
    turns: Option<f64>,
    /// Leave the ends open instead of capping them.
    #[arg(long)]
    open: bool,
    /// Target edge length (cm).
    #[arg(long)]
    edge: Option<f64>,
    /// Amplitude of a uniform random offset on every coordinate (cm).
    #[arg(long)]
    noise: Option<f64>,
    #[arg(long)]
    seed: Option<u64>,
    /// Paint N equal bands along the tube as groups band1..bandN (ASCII STL
    /// writes one `solid` block per group).
    #[arg(long, default_value_t = 0)]
    bands: usize,
    /// Units to write the file in.
    #[arg(long, default_value = "cm", value_parser = ["mm", "cm", "m"])]
    units: String,
    /// Write ASCII STL.
    #[arg(long)]
    ascii: bool,
}

/// A line on standard output. A closed pipe (`| head`) ends the program
/// quietly; any other write error (a full device) is a failure, exit 1.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*).map_err(stdout_error)?
    }};
}

fn stdout_error(e: std::io::Error) -> Error {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        Error::OutputClosed
    } else {
        Error::internal(format!("cannot write to standard output: {e}"))
    }
}

fn main() {
    let cli = Cli::parse();
    let ui = Ui::new(cli.quiet);
    let code = match run(cli, ui) {
        Ok(()) => 0,
        Err(Error::OutputClosed) => 0,
        Err(e) => {
            // every error is one line, whatever a reader's message held
            let msg = e.to_string();
            let one: Vec<&str> = msg
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            ui::say(&format!("error: {}", one.join("; ")));
            e.exit_code()
        }
    };
    std::process::exit(code);
}

fn run(cli: Cli, ui: Ui) -> Result<()> {
    match cli.cmd {
        Cmd::Make(a) => make(a, ui),
        Cmd::Run(a) => rerun(a, ui),
        Cmd::Status(a) => status(a),
        Cmd::Clean(a) => clean(a, ui),
        Cmd::Sample(a) => sample(a, ui),
        Cmd::Templates { what } => templates(what),
        Cmd::Check(a) => check(a, ui),
        Cmd::Preview(a) => preview(a, ui),
        Cmd::Solve(a) => solve(a, ui),
        Cmd::Export {
            what: ExportCmd::Dolfinx(a),
        } => export_dolfinx(a, ui),
        Cmd::Compare(a) => compare(a),
    }
}

fn parse_sets(sets: &[String]) -> Result<Vec<(String, toml::Value)>> {
    sets.iter().map(|s| params::parse_set(s)).collect()
}

/// `--json` of `make` and `run`: every stage of the case in order (as
/// `status` lists them), with what this run did to it: `ran`, `reused` (its
/// cached result), or `not needed` (outside what the run was asked for).
fn print_runs(case: &Case, params: &Params, runs: &[StageRun]) -> Result<()> {
    let plan = runner::plan_for_status(case, params)?;
    let stages: Vec<serde_json::Value> = plan
        .iter()
        .map(|p| {
            let name = p.stage.name();
            match runs.iter().find(|r| r.name == name) {
                Some(r) => json!({
                    "name": r.name,
                    "key": r.key,
                    "action": if r.cached { "reused" } else { "ran" },
                    "cached": r.cached,
                    "seconds": r.seconds,
                    "dir": r.dir.display().to_string(),
                }),
                None => json!({
                    "name": name,
                    "key": p.key,
                    "action": "not needed",
                    "cached": pipeline::cache::Store::new(&case.dir).lookup(name, &p.key).is_some(),
                    "seconds": null,
                    "dir": pipeline::cache::Store::new(&case.dir).dir(name, &p.key).display().to_string(),
                }),
            }
        })
        .collect();
    let doc = json!({
        "case": case.dir.display().to_string(),
        "stages": stages,
    });
    out!("{}", serde_json::to_string_pretty(&doc).unwrap_or_default());
    Ok(())
}

fn use_gmsh(p: &Option<PathBuf>) {
    if let Some(p) = p {
        // gmsh runs inside the stage directory: make the path absolute
        let abs = std::fs::canonicalize(p).unwrap_or_else(|_| p.clone());
        // read by `pipeline::gmsh::locate`; set before any thread starts
        std::env::set_var(pipeline::gmsh::ENV, abs);
    }
}

fn make(a: MakeArgs, ui: Ui) -> Result<()> {
    let json = a.common.json;
    let mut case_dir = None;
    let result = make_case(a, ui, &mut case_dir);
    if let (Err(e), true) = (&result, json) {
        // one JSON document on stdout, failures too: which stage, what, exit
        // class (the stage is null when no stage ran: a bad input path or
        // parameter is refused before any)
        let failed = case_dir.as_ref().and_then(|d: &PathBuf| {
            let case = Case::open(d).ok()?;
            let params = case.params().ok()?;
            let plan = runner::plan_for_status(&case, &params).ok()?;
            runner::status(&case, &plan)
                .into_iter()
                .find(|s| s.state != "fresh")
                .map(|s| s.name)
        });
        let doc = json!({
            "case": case_dir.as_ref().map(|d| d.display().to_string()),
            "error": {
                "stage": failed,
                "message": e.to_string(),
                "exit_status": e.exit_code(),
                "class": if e.exit_code() == 2 { "input" } else { "internal" },
            },
        });
        use std::io::Write as _;
        let text = serde_json::to_string_pretty(&doc).unwrap_or_default();
        let _ = writeln!(std::io::stdout().lock(), "{text}");
    }
    result
}

fn make_case(a: MakeArgs, ui: Ui, case_dir: &mut Option<PathBuf>) -> Result<()> {
    use_gmsh(&a.common.gmsh);
    let input = match &a.input {
        Some(p) => {
            let abs = std::fs::canonicalize(p)
                .map_err(|e| Error::input(format!("cannot open input `{}`: {e}", p.display())))?;
            if !abs.is_file() {
                return Err(Error::input(format!(
                    "input `{}` is not a file",
                    p.display()
                )));
            }
            Some(abs)
        }
        None => None,
    };
    if input.is_none() && a.template.is_none() {
        return Err(Error::input(
            "give a surface file or a template with built-in geometry, e.g. \
             `pipeline make patient.stl` or `pipeline make --template colon-healthy`",
        ));
    }
    if let (None, Some(t)) = (&input, &a.template) {
        let tpl = params::load_template(t)?;
        if tpl.needs_input {
            return Err(Error::input(format!(
                "template `{}` is for a patient's surface and has no built-in geometry; \
                 give the surface file: `pipeline make patient.stl --template {}`",
                tpl.name, tpl.name
            )));
        }
    }
    let mut sets = parse_sets(&a.common.set)?;
    if let Some(u) = &a.units {
        sets.push(("ingest.units".into(), toml::Value::String(u.clone())));
    }
    if let Some(p) = &a.part {
        sets.push(("ingest.part".into(), toml::Value::String(p.clone())));
    }
    let config = CaseConfig {
        input,
        template: a.template.clone(),
        set: sets.into_iter().collect(),
    };
    // resolve before touching the disk: a bad parameter creates nothing
    let tmp_case = Case {
        dir: PathBuf::new(),
        config: config.clone(),
    };
    let params = tmp_case.params()?;
    let out = match (&a.out, &a.input, &a.template) {
        (Some(o), _, _) => o.clone(),
        (None, Some(i), _) => PathBuf::from(format!(
            "{}.case",
            i.file_stem()
                .map(|s| s.to_string_lossy())
                .unwrap_or_default()
        )),
        (None, None, Some(t)) => PathBuf::from(format!(
            "{}.case",
            Path::new(t)
                .file_stem()
                .map(|s| s.to_string_lossy())
                .unwrap_or_default()
        )),
        (None, None, None) => PathBuf::from("case"),
    };
    let created_now = !out.exists();
    let (case, _lock) = Case::create(&out, config, !a.common.no_wait, |m| ui.note(m))?;
    // `make` describes the whole case: its command line replaces what the
    // case held. Say what that drops (overrides saved by `run --set`).
    if let Ok(before) = Case::open(&case.dir) {
        let dropped: Vec<String> = before
            .config
            .set
            .iter()
            .filter(|(k, _)| !case.config.set.contains_key(*k))
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        if !dropped.is_empty() {
            ui.note(&format!(
                "note: `make` sets the case from its own command line; it drops the saved override(s) {} \
                 (add `--set` for each to keep them, or use `pipeline run STAGE {}` to rebuild with them)",
                dropped.join(" "),
                case.dir.display()
            ));
        }
    }
    let result = (|| {
        case.save_config()?;
        let plan = runner::plan(&case, &params)?;
        let targets = match &a.until {
            Some(s) => vec![s.as_str()],
            None => stage::names(),
        };
        runner::execute(&case, &params, &plan, &targets, &[], ui)
    })();
    match result {
        Ok(runs) => {
            if a.common.json {
                print_runs(&case, &params, &runs)?;
            }
            ui.note(&format!("case ready: {}", case.dir.display()));
            Ok(())
        }
        Err(e) => {
            *case_dir = Some(case.dir.clone());
            let committed = stage::names()
                .iter()
                .any(|n| !pipeline::cache::Store::new(&case.dir).records(n).is_empty());
            if created_now && matches!(e, Error::Input(_)) && !committed {
                // nothing useful was made: leave no half-made case behind
                let _ = std::fs::remove_dir_all(&case.dir);
            }
            Err(e)
        }
    }
}

fn rerun(a: RunArgs, ui: Ui) -> Result<()> {
    use_gmsh(&a.common.gmsh);
    let mut case = Case::open(&a.dir)?;
    let _lock = case::lock(&case.dir, !a.common.no_wait, |m| ui.note(m))?;
    // re-read under the lock: another run may have changed it meanwhile
    case = Case::open(&a.dir)?;
    for (k, v) in parse_sets(&a.common.set)? {
        case.config.set.insert(k, v);
    }
    let params = case.params()?;
    case.save_config()?;
    let plan = runner::plan(&case, &params)?;
    let targets = stage::downstream_of(&a.stage);
    let force: Vec<&str> = if a.force {
        vec![a.stage.as_str()]
    } else {
        vec![]
    };
    let runs = runner::execute(&case, &params, &plan, &targets, &force, ui)?;
    if a.common.json {
        print_runs(&case, &params, &runs)?;
    }
    Ok(())
}

fn status(a: StatusArgs) -> Result<()> {
    let case = Case::open(&a.dir)?;
    let params: Params = case.params()?;
    let plan = runner::plan_for_status(&case, &params)?;
    let st = runner::status(&case, &plan);
    if a.json {
        let doc = json!({
            "case": case.dir.display().to_string(),
            "stages": st,
        });
        out!("{}", serde_json::to_string_pretty(&doc).unwrap_or_default());
        return Ok(());
    }
    out!("case {}", case.dir.display());
    if let Some(i) = &case.config.input {
        out!("input {}", i.display());
    }
    if let Some(t) = &case.config.template {
        out!("template {t}");
    }
    for (k, v) in &case.config.set {
        out!("set {k} = {v}");
    }
    let name_w = st.iter().map(|s| s.name.len()).max().unwrap_or(0).max(5);
    let state_w = st.iter().map(|s| s.state.len()).max().unwrap_or(0).max(5);
    out!(
        "{:<name_w$}  {:<state_w$}  {:<12}  time",
        "stage",
        "state",
        "key"
    );
    for s in &st {
        let secs = s
            .seconds
            .map(|x| format!("{x:.2} s"))
            .unwrap_or_else(|| "-".into());
        out!(
            "{:<name_w$}  {:<state_w$}  {:<12}  {}",
            s.name,
            s.state,
            &s.key[..s.key.len().min(12)],
            secs
        );
        for r in &s.reasons {
            out!("{:name_w$}  because {r}", "");
        }
    }
    Ok(())
}

fn clean(a: CleanArgs, ui: Ui) -> Result<()> {
    let case = Case::open(&a.dir)?;
    let lock = case::lock(&case.dir, true, |m| ui.note(m))?;
    // the bundle is a copy of cached results; solver results (results/)
    // cost far more to recompute and are kept
    for sub in [".cache", "stages", pipeline::steps::bundle::DIR] {
        let p = case.dir.join(sub);
        if p.exists() {
            std::fs::remove_dir_all(&p).map_err(|e| Error::io("cannot remove", &p, e))?;
        }
    }
    if a.all {
        // still under the lock: a run waiting for it finds the case gone and
        // starts a new one
        std::fs::remove_dir_all(&case.dir).map_err(|e| Error::io("cannot remove", &case.dir, e))?;
        drop(lock);
        ui.note(&format!("removed {}", case.dir.display()));
    } else {
        drop(lock);
        ui.note(&format!(
            "cleaned {} (configuration and solver results/ kept; `pipeline run ingest {}` rebuilds)",
            case.dir.display(),
            case.dir.display()
        ));
    }
    Ok(())
}

fn sample(a: SampleArgs, ui: Ui) -> Result<()> {
    let shape = Shape::from_name(&a.shape)
        .ok_or_else(|| Error::input(format!("unknown shape `{}`", a.shape)))?;
    let d = shape.defaults();
    let p = SampleParams {
        shape,
        radius: a.radius.unwrap_or(d.radius),
        length: a.length.unwrap_or(d.length),
        bend_radius: a.bend_radius.unwrap_or(d.bend_radius),
        angle_deg: a.angle.unwrap_or(d.angle_deg),
        gap: a.gap.unwrap_or(d.gap),
        pitch: a.pitch.unwrap_or(d.pitch),
        turns: a.turns.unwrap_or(d.turns),
        capped: !a.open,
        edge: a.edge.unwrap_or(d.edge),
        noise: a.noise.unwrap_or(d.noise),
        seed: a.seed.unwrap_or(d.seed),
        bands: a.bands,
    };
    let mut s =
        samples::generate(&p).map_err(|e| Error::input(format!("sample {}: {e}", a.shape)))?;
    let units = stages::ingest::Units::parse(&a.units).unwrap_or(stages::ingest::Units::Cm);
    s.surface.scale(1.0 / units.to_cm());
    let ext = a
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let mut buf = Vec::new();
    match ext.as_deref() {
        Some("vtp") => gut_mesh::io::vtk::write_vtp(&s.surface, &mut buf)
            .map_err(|e| Error::internal(format!("cannot encode VTP: {e}")))?,
        Some("stl") | None => {
            let r = if a.ascii {
                gut_mesh::io::stl::write_ascii(&s.surface, &mut buf)
            } else {
                gut_mesh::io::stl::write_binary(&s.surface, &mut buf)
            };
            r.map_err(|e| Error::internal(e.to_string()))?
        }
        Some(other) => {
            return Err(Error::input(format!(
                "cannot write `.{other}`: use a .stl or .vtp output file"
            )))
        }
    }
    std::fs::write(&a.out, &buf).map_err(|e| Error::io("cannot write", &a.out, e))?;
    ui.note(&format!(
        "wrote {} ({} triangles, {}, centreline {:.2} cm, units {})",
        a.out.display(),
        s.surface.triangles.len(),
        if p.capped { "capped" } else { "open" },
        s.centreline.length(),
        a.units
    ));
    Ok(())
}

fn templates(what: Option<TemplatesCmd>) -> Result<()> {
    match what.unwrap_or(TemplatesCmd::List) {
        TemplatesCmd::List => {
            for (name, _) in BUILTIN_TEMPLATES {
                let t = params::load_template(name)?;
                out!("{:<20} {}", t.name, t.description);
            }
        }
        TemplatesCmd::Show { name } => {
            let t = params::load_template(&name)?;
            let p = Params::resolve(Some(&t), &[])?;
            out!("# template {} ({})\n{}", t.name, t.origin, p.to_toml());
        }
    }
    Ok(())
}

fn check(a: CheckArgs, ui: Ui) -> Result<()> {
    let reading = case::read_lock(&pipeline::check::locate(&a.dir), |m| ui.note(m))?;
    let r = pipeline::check::check(&a.dir);
    drop(reading);
    if a.json {
        out!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| Error::internal(e.to_string()))?
        );
    } else {
        out!("bundle {}", r.bundle.display());
        for (k, v) in &r.summary {
            match v {
                serde_json::Value::Array(a) => out!(
                    "  {k}: {}",
                    a.iter()
                        .filter_map(|x| x.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                v => out!("  {k}: {v}"),
            }
        }
        if r.valid {
            out!("valid");
        }
    }
    if r.valid {
        Ok(())
    } else {
        Err(Error::input(format!(
            "the bundle `{}` is not valid ({} problem{}):\n  {}",
            r.bundle.display(),
            r.problems.len(),
            if r.problems.len() == 1 { "" } else { "s" },
            r.problems.join("\n  ")
        )))
    }
}

fn export_dolfinx(a: ExportDolfinxArgs, ui: Ui) -> Result<()> {
    let bundle = pipeline::check::locate(&a.case);
    let out = a.out.unwrap_or_else(|| {
        // <case>.dolfinx beside the case (or beside a bare bundle)
        let case_dir = match bundle.parent() {
            Some(p) if bundle.file_name().is_some_and(|n| n == "bundle") => p.to_path_buf(),
            _ => bundle.clone(),
        };
        let name = case_dir
            .file_name()
            .map(|n| n.to_string_lossy().trim_end_matches(".case").to_string())
            .unwrap_or_else(|| "case".into());
        case_dir
            .parent()
            .unwrap_or(Path::new("."))
            .join(format!("{name}.dolfinx"))
    });
    let reading = case::read_lock(&bundle, |m| ui.note(m))?;
    let done = pipeline::export::dolfinx(&a.case, &out, a.force)?;
    drop(reading);
    out!(
        "dolfinx scripts for {} in {}
run: mpirun -n 2 python3 {} --t-end 120
then: pipeline compare <ours: pipeline solve's results/ep> {}",
        done.bundle.display(),
        done.dir.display(),
        done.dir.join("solve_ep.py").display(),
        done.dir.join("results").join("ep").display()
    );
    ui.note(&format!("wrote {}", done.files.join(", ")));
    Ok(())
}

fn compare(a: CompareArgs) -> Result<()> {
    let (x, y) = (
        pipeline::compare::read(&a.a)?,
        pipeline::compare::read(&a.b)?,
    );
    let c = pipeline::compare::compare(&x, &y)?;
    if a.json {
        out!(
            "{}",
            serde_json::to_string_pretty(&c).map_err(|e| Error::internal(e.to_string()))?
        );
    } else {
        out!("{}", pipeline::compare::table(&c).trim_end());
    }
    Ok(())
}

fn preview(a: PreviewArgs, ui: Ui) -> Result<()> {
    use pipeline::steps::bundle::{render_previews, PREVIEW_DIR, PREVIEW_WIDTH};
    let bundle = pipeline::check::locate(&a.dir);
    if !(64..=8192).contains(&a.width) {
        return Err(Error::input(format!(
            "--width {}: give 64 to 8192 pixels",
            a.width
        )));
    }
    let out = match a.out {
        Some(o) => o,
        None if a.width != PREVIEW_WIDTH => {
            return Err(Error::input(format!(
                "--width {} needs --out DIR: the bundle's own previews are {PREVIEW_WIDTH} pixels wide, as case.json lists them",
                a.width
            )))
        }
        None => bundle.join(PREVIEW_DIR),
    };
    let _reading = case::read_lock(&bundle, |m| ui.note(m))?;
    let cm = pipeline::check::read_case_mesh(&bundle)?;
    let bodies = pipeline::check::read_bodies(&bundle)?;
    let refs: Vec<&stages::bundle::CaseMesh> = bodies.iter().collect();
    let line = pipeline::check::read_centreline_csv(&bundle)?;
    let files = render_previews(&cm, &refs, &line, a.width, &out)?;
    for (f, what) in &files {
        ui.note(&format!("{}: {what}", out.join(f).display()));
    }
    Ok(())
}

/// The options a physics does not read are refused, not ignored, and the
/// luminal pressure is checked against its range, before the bundle is
/// opened.
fn check_solve_args(a: &SolveArgs) -> Result<()> {
    let given: [(&str, bool); 9] = [
        ("--t-end", a.t_end.is_some()),
        ("--t-start", a.t_start.is_some()),
        ("--output-every", a.output_every.is_some()),
        ("--frames-every", a.frames_every.is_some()),
        ("--checkpoint-every", a.checkpoint_every.is_some()),
        ("--from", a.from.is_some()),
        ("--pressure", a.pressure.is_some()),
        ("--literal-gamma", a.literal_gamma),
        ("--gamma-at", a.gamma_at.is_some()),
    ];
    // what each physics reads of the options above
    let reads: &[&str] = match a.physics {
        Physics::Mech => &["--pressure"],
        Physics::Em => &[
            "--t-end",
            "--t-start",
            "--output-every",
            "--frames-every",
            "--from",
            "--pressure",
            "--literal-gamma",
            "--gamma-at",
        ],
        _ => &[
            "--t-end",
            "--t-start",
            "--output-every",
            "--frames-every",
            "--checkpoint-every",
            "--from",
        ],
    };
    let stray: Vec<&str> = given
        .iter()
        .filter(|(name, on)| *on && !reads.contains(name))
        .map(|(name, _)| *name)
        .collect();
    if !stray.is_empty() {
        let what = match a.physics {
            Physics::Mech => {
                "a static inflation in load steps (--pressure, --load-steps), with no time"
            }
            Physics::Em => "the coupled run from an EP state",
            Physics::Ep => "the electrophysiology alone",
        };
        return Err(Error::input(format!(
            "{} do{} not apply to --physics {}: it is {what}",
            stray.join(", "),
            if stray.len() == 1 { "es" } else { "" },
            a.physics.name()
        )));
    }
    if let Some(p) = a.pressure {
        if !p.is_finite() {
            return Err(Error::input(format!(
                "--pressure {p}: must be a number of kPa"
            )));
        }
        if let Some(why) = pipeline::params::problem("lumen.pressure", &toml::Value::Float(p)) {
            return Err(Error::input(format!(
                "--pressure {p}: {why} kPa (a luminal pressure; `lumen.pressure` has the same range)"
            )));
        }
    }
    Ok(())
}

fn solve(a: SolveArgs, ui: Ui) -> Result<()> {
    check_solve_args(&a)?;
    match a.physics {
        Physics::Mech => return solve_mech(a, ui),
        Physics::Em => return solve_em(a, ui),
        Physics::Ep => {}
    }
    let o = pipeline::solve::Options {
        t_end: a.t_end.unwrap_or(1000.0),
        dt: a.dt,
        output_every: a.output_every.unwrap_or(1.0),
        mass: a.mass.mass(),
        precision: if a.factor == Factor::Single {
            gut_solver::ep::Precision::Single
        } else {
            gut_solver::ep::Precision::Double
        },
        frames_every: (!a.no_frames).then_some(a.frames_every.unwrap_or(10.0)),
        results: a.results,
        sets: parse_sets(&a.set)?,
        max_steps: a.max_steps,
        checkpoint_every: a.checkpoint_every,
        from: a.from,
        t_start: a.t_start,
    };
    let r = pipeline::solve::solve_ep(&a.dir, &o, ui)?;
    let s = &r.summary;
    if a.json {
        out!(
            "{}",
            serde_json::to_string_pretty(s).map_err(|e| Error::internal(e.to_string()))?
        );
    }
    let num = |k: &str, d: usize| {
        s[k].as_f64()
            .map(|x| format!("{x:.d$}"))
            .unwrap_or_else(|| "—".into())
    };
    let window = pipeline::solve::WINDOW;
    let frequency = match s["frequency_cpm"].as_f64() {
        Some(f) => format!("{f:.3} cpm"),
        None if s["t_reached_s"].as_f64().unwrap_or(0.0) < window => format!(
            "— (it is measured over a {window:.0} s window: run at least --t-end {window:.0})"
        ),
        None => "— (fewer than two waves at some probe in the last window)".to_string(),
    };
    ui.note(&format!(
        "ep{}: t = {} s, {} nodes; frequency {frequency} (proximal intrinsic {} cpm), entrained at {} s (1 % spread; {} s at 0.1 %), CV {} cm/s; {} steps/s",
        if r.cached { " (reused: the results of an identical run)" } else { "" },
        num("t_reached_s", 1),
        s["nodes"],
        num("proximal_intrinsic_cpm", 3),
        num("entrained_at_s", 0),
        s["entrainment"]["spread_0.1_percent"]["entrained_at_s"]
            .as_f64()
            .map(|x| format!("{x:.0}"))
            .unwrap_or_else(|| "—".into()),
        num("cv_cm_per_s", 2),
        num("steps_per_second", 1),
    ));
    ui.note(&format!("results: {}", r.dir.display()));
    if s["complete"] != true {
        // interrupted (Ctrl-C): what was computed is kept; 128 + SIGINT
        std::process::exit(130);
    }
    Ok(())
}

/// A summary as JSON on stdout (`--json`).
fn print_summary(s: &serde_json::Value) -> Result<()> {
    out!(
        "{}",
        serde_json::to_string_pretty(s).map_err(|e| Error::internal(e.to_string()))?
    );
    Ok(())
}

/// A summary's number with `d` decimals, or a dash.
fn fixed(v: &serde_json::Value, d: usize) -> String {
    v.as_f64()
        .map(|x| format!("{x:.d$}"))
        .unwrap_or_else(|| "—".into())
}

fn solve_mech(a: SolveArgs, ui: Ui) -> Result<()> {
    if !a.set.is_empty() {
        return Err(Error::input(
            "--set applies to --physics ep; mech reads the bundle's material",
        ));
    }
    let o = pipeline::solve::MechOptions {
        pressure: a.pressure,
        load_steps: a.load_steps,
        springs: !a.no_springs,
        stab: a.stab,
        bulk: a.bulk,
        thinned: a.thinned.thinned(),
        frames: !a.no_frames,
        results: a.results,
        single_factor: a.factor == Factor::Single,
    };
    let r = pipeline::solve::solve_mech(&a.dir, &o, ui)?;
    let s = &r.summary;
    if a.json {
        print_summary(s)?;
    }
    let f = fixed;
    ui.note(&format!(
        "mech{}: p₀ = {} kPa in {} load steps, {} nodes; max |u| {} cm, J {}…{} (1st–99th percentile of the cells {}…{}), Newton {} iterations per step (max {})",
        if r.cached { " (reused: the results of an identical run)" } else { "" },
        f(&s["pressure_reached_kpa"], 3),
        s["load_steps"],
        s["nodes"],
        f(&s["max_displacement_cm"], 4),
        f(&s["J_range"][0], 4),
        f(&s["J_range"][1], 4),
        f(&s["J_percentiles_1_99"][0], 4),
        f(&s["J_percentiles_1_99"][1], 4),
        f(&s["newton"]["iterations_mean"], 1),
        s["newton"]["iterations_max"],
    ));
    ui.note(&format!("results: {}", r.dir.display()));
    if s["complete"] != true {
        std::process::exit(130);
    }
    Ok(())
}

fn solve_em(a: SolveArgs, ui: Ui) -> Result<()> {
    if !a.set.is_empty() {
        return Err(Error::input(
            "--set applies to --physics ep; em reads the bundle's parameters",
        ));
    }
    let t_start = a.t_start.unwrap_or(0.0);
    let o = pipeline::solve::EmOptions {
        t_start,
        t_end: a.t_end.unwrap_or(t_start + 12.0),
        dt: a.dt,
        mass: a.mass.mass(),
        mech_every: a.mech_every,
        output_every: a.output_every.unwrap_or(0.2),
        frames_every: (!a.no_frames).then_some(a.frames_every.unwrap_or(2.0)),
        pressure: a.pressure,
        springs: !a.no_springs,
        stab: a.stab,
        bulk: a.bulk,
        thinned: a.thinned.thinned(),
        ramp: a.ramp,
        literal_gamma: a.literal_gamma,
        gamma_at: match a.gamma_at {
            Some(GammaAt::Points) => gut_solver::mech::GammaAt::Points,
            Some(GammaAt::Cells) | None => gut_solver::mech::GammaAt::Cells,
        },
        from: a.from,
        results: a.results,
        single_factor: a.factor == Factor::Single,
    };
    let r = pipeline::solve::solve_em(&a.dir, &o, ui)?;
    let s = &r.summary;
    if a.json {
        print_summary(s)?;
    }
    let f = fixed;
    ui.note(&format!(
        "em{}: t = {} → {} s, {} nodes; max |u| {} cm, J {}…{} (1st–99th percentile of the cells {}…{}), Newton {} iterations per step (max {}), {} s per coupled step",
        if r.cached { " (reused: the results of an identical run)" } else { "" },
        f(&s["t_start_s"], 1),
        f(&s["t_reached_s"], 1),
        s["nodes"],
        f(&s["max_displacement_cm"], 3),
        f(&s["J_range"][0], 3),
        f(&s["J_range"][1], 3),
        f(&s["J_percentiles_1_99"][0], 3),
        f(&s["J_percentiles_1_99"][1], 3),
        f(&s["newton"]["iterations_mean"], 1),
        s["newton"]["iterations_max"],
        f(&(s["wall_seconds"].as_f64().unwrap_or(0.0) / s["mechanics_solves"].as_f64().unwrap_or(1.0).max(1.0)).into(), 2),
    ));
    ui.note(&format!("results: {}", r.dir.display()));
    if s["complete"] != true {
        std::process::exit(130);
    }
    Ok(())
}
