//! The `caaps` command line.
//!
//! ```text
//! caaps                         the main job: the embedded Pendulum study
//! caaps run CONFIG.toml         the whole study (skips stages already done)
//! caaps train-policies CONFIG   stage 1: the candidate policy set
//! caaps train-selector CONFIG   stage 2: one selector per w
//! caaps evaluate CONFIG         stage 3: baselines and meta-policies
//! caaps report CONFIG           stage 4: report.md, report.json, plots
//! caaps rover EXPERIMENT [CONFIG] the rover study: placement, traverse, select
//! caaps envs                    the environment registry, with spaces
//! caaps info FILE               a model file's architecture, parameters and FLOPs
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result};
use caaps::experiment::{ExperimentConfig, ExperimentError, Printer, Study};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "caaps",
    version,
    about = "Context-Aware Adaptive Policy Selection"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// List the registered environments with their spaces and time limits.
    Envs,
    /// The whole study of CONFIG: train (or load) the candidates, train a
    /// selector per w, evaluate, report. Stages already done are skipped.
    Run(StudyArgs),
    /// Stage 1: train (or check) the candidate policy set.
    TrainPolicies(StudyArgs),
    /// Stage 2: train one selector per w.
    TrainSelector(StudyArgs),
    /// Stage 3: evaluate baselines and meta-policies on the same seeds.
    Evaluate(StudyArgs),
    /// Stage 4: write report.md, report.json and the plots.
    Report(StudyArgs),
    /// The rover study (thesis chapter 4): ACE vs OBKS in an arc planner.
    Rover {
        /// `placement` (Fig. 4.1), `traverse` (Fig. 4.2) or `select`
        /// (the learned checker selector, Fig. 4.3).
        experiment: String,
        /// A TOML config (default: the built-in defaults of caaps-obks).
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "runs/rover")]
        out: PathBuf,
    },
    /// The model zoo: list the sets under FOLDER (default `models`) with
    /// their manifests' numbers, checking every file's sha256; or `zoo add
    /// STUDY DEST`, ship an evaluated study's models as sets.
    Zoo {
        /// `add`: ship a study's models.
        #[command(subcommand)]
        action: Option<ZooAction>,
        /// A zoo folder, or one set's folder, to list.
        folder: Option<PathBuf>,
    },
    /// Show a model file's architecture, parameter count and FLOPs.
    Info {
        /// A `.safetensors` policy or selector file.
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// What `caaps zoo` does besides listing.
#[derive(Subcommand)]
enum ZooAction {
    /// Ship an evaluated study's single policies and selectors as zoo sets
    /// (one per training seed), with manifests written from the files and
    /// from evaluation.json.
    Add {
        /// The study's folder (`runs/NAME`).
        study: PathBuf,
        /// Where the set goes (`models/NAME`); must not hold a set yet.
        dest: PathBuf,
    },
}

/// Arguments of the study commands.
#[derive(clap::Args)]
struct StudyArgs {
    /// The study's TOML config (default: the embedded Pendulum study,
    /// examples/configs/pendulum.toml).
    config: Option<PathBuf>,
    /// Redo the stage(s) even when their results exist.
    #[arg(long)]
    force: bool,
    /// Write to this folder instead of the config's `out_dir`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
    /// Spread the black-box stages' populations and the evaluation's
    /// episodes over the ranks of an MPI job (`mpirun -np N caaps run
    /// CONFIG --mpi`), as `[execution] evaluator = "mpi"` does, and as a
    /// start by `mpirun` with more than one rank does without it; the same
    /// numbers as a local run. Needs a binary built with `--features mpi`.
    #[arg(long)]
    mpi: bool,
}

/// The main job's config, embedded so that `cargo run --release` needs no
/// file.
const DEFAULT_CONFIG: &str = include_str!("../examples/configs/pendulum.toml");

/// Runs `f` on the study of `args`, opened (its folder claimed and
/// checked), with the printer of its events: on this machine, or as one
/// rank of an MPI job (`--mpi` or `[execution] evaluator = "mpi"`, see
/// [`cluster`]).
fn with_study(args: &StudyArgs, f: impl FnOnce(&Study, &mut Printer) -> Result<()>) -> Result<()> {
    let mut cfg = match &args.config {
        Some(p) => ExperimentConfig::from_file(p)?,
        None => ExperimentConfig::from_toml(
            DEFAULT_CONFIG,
            "examples/configs/pendulum.toml (embedded)",
        )?,
    };
    if let Some(o) = &args.out {
        cfg.out_dir = Some(o.clone());
    }
    let mut printer = Printer {
        progress: !args.quiet,
        silent: false,
    };
    // Started by `mpirun -np N` with N > 1: the ranks are one job, never N
    // studies on one folder.
    let launched = ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"]
        .iter()
        .filter_map(|v| std::env::var(v).ok())
        .any(|n| n.trim().parse::<usize>().is_ok_and(|n| n > 1));
    if args.mpi || launched || !cfg.execution.evaluator.is_local() {
        let why = if args.mpi {
            "--mpi"
        } else if launched {
            "a start by mpirun with more than one rank"
        } else {
            "[execution] evaluator = \"mpi\""
        };
        return cluster::run(cfg, args.force, why, &mut printer, f);
    }
    let mut s = Study::new(cfg, args.force)?;
    s.open(&mut printer)?;
    f(&s, &mut printer)
}

/// The study as one rank of an MPI job (the `mpi` feature).
///
/// Every rank runs the same study (SPMD, a replicated trainer): the
/// black-box stages and the evaluation stage go through caaps-mpi's
/// `MpiEvaluator`, whose collective steps make rank 0's population the one
/// every rank evaluates a block of and give every rank the same
/// fitnesses, so all ranks hold the same state. Rank 0 alone works in the
/// study folder: it opens it (lock, sweep, refusal of files trained
/// otherwise); then every other rank copies that folder (the shared
/// filesystem of a cluster; on one machine, the same disk) to a scratch
/// folder of its own under the temporary directory, which it works in and
/// removes at the end. So rank `k` starts from rank 0's checkpoints and
/// model files, a resumed MPI run continues a local run's checkpoint and
/// the reverse, and nothing but rank 0 writes to the study folder. Stages
/// that are not black-box (PPO, DAgger, REINFORCE) run on every rank, to
/// the same result (they are deterministic).
#[cfg(feature = "mpi")]
mod cluster {
    use std::path::{Path, PathBuf};
    use std::sync::Arc;

    use anyhow::{Context, Result};
    use caaps::experiment::{ExperimentConfig, Study};

    use super::Printer;

    /// The rank prefix of this process' error lines (empty off MPI).
    pub static RANK: std::sync::OnceLock<String> = std::sync::OnceLock::new();

    pub fn run(
        cfg: ExperimentConfig,
        force: bool,
        _why: &str,
        printer: &mut Printer,
        f: impl FnOnce(&Study, &mut Printer) -> Result<()>,
    ) -> Result<()> {
        let mpi = caaps_mpi::init().context("initialising MPI")?;
        let (rank, size) = (mpi.rank(), mpi.size());
        let _ = RANK.set(format!("[rank {rank} of {size}] "));
        // On an error MPI is not finalised: the process exits non-zero and
        // mpirun ends the job (fail-stop), instead of a finalise that
        // could wait on a rank still in a collective step.
        let mpi = std::mem::ManuallyDrop::new(mpi);
        let scratch = (rank != 0).then(|| scratch_dir(&cfg.out_dir(), rank));
        let out = run_rank(&mpi, cfg, force, scratch.as_deref(), printer, f);
        if let Some(d) = &scratch {
            let _ = std::fs::remove_dir_all(d);
        }
        if out.is_ok() {
            drop(std::mem::ManuallyDrop::into_inner(mpi));
        }
        out
    }

    /// This rank's scratch folder for the study folder `shared`: one name
    /// per folder and rank (a run that was killed left its folder, which
    /// the next run on the study replaces; rank 0's lock keeps two jobs
    /// off one study).
    fn scratch_dir(shared: &Path, rank: usize) -> PathBuf {
        use std::hash::{Hash, Hasher};
        let abs = std::path::absolute(shared).unwrap_or_else(|_| shared.to_path_buf());
        let mut h = std::hash::DefaultHasher::new();
        abs.hash(&mut h);
        std::env::temp_dir().join(format!("caaps-mpi-{:016x}-rank{rank}", h.finish()))
    }

    fn run_rank(
        mpi: &caaps_mpi::Mpi,
        mut cfg: ExperimentConfig,
        force: bool,
        scratch: Option<&Path>,
        printer: &mut Printer,
        f: impl FnOnce(&Study, &mut Printer) -> Result<()>,
    ) -> Result<()> {
        let shared = cfg.out_dir();
        // Rank 0 opens the study folder; the others wait for its outcome.
        let opened = if mpi.is_root() {
            Study::new(cfg.clone(), force).and_then(|mut s| s.open(printer).map(|()| s))
        } else {
            Study::new(cfg.clone(), force)
        };
        let status = opened.as_ref().map(|_| ()).map_err(|e| format!("{e}"));
        mpi.agree(status.clone())?;
        let mut study = opened?;
        if let Some(dir) = scratch {
            printer.silent = true;
            printer.progress = false;
            let prepared = (|| -> Result<Study> {
                if dir.exists() {
                    std::fs::remove_dir_all(dir)
                        .with_context(|| format!("removing {}", dir.display()))?;
                }
                copy_folder(&shared, dir)?;
                cfg.out_dir = Some(dir.to_path_buf());
                let mut s = Study::new(cfg, force)?;
                s.open(printer)?;
                Ok(s)
            })();
            mpi.agree(prepared.as_ref().map(|_| ()).map_err(|e| format!("{e:#}")))?;
            study = prepared?;
        } else {
            mpi.agree(Ok(()))?;
        }
        let evaluator = mpi.evaluator(None)?;
        let study = study.with_evaluator(Arc::new(evaluator));
        f(&study, printer)
    }

    /// Copies the folder `from` to `to`, less its lock.
    fn copy_folder(from: &Path, to: &Path) -> Result<()> {
        std::fs::create_dir_all(to).with_context(|| format!("creating {}", to.display()))?;
        for entry in
            std::fs::read_dir(from).with_context(|| format!("reading {}", from.display()))?
        {
            let entry = entry?;
            let (src, dst) = (entry.path(), to.join(entry.file_name()));
            if entry.file_name() == caaps::experiment::study::layout::LOCK {
                continue;
            }
            if entry.file_type()?.is_dir() {
                copy_folder(&src, &dst)?;
            } else {
                std::fs::copy(&src, &dst)
                    .with_context(|| format!("copying {} to {}", src.display(), dst.display()))?;
            }
        }
        Ok(())
    }
}

/// Without the `mpi` feature: a clear refusal.
#[cfg(not(feature = "mpi"))]
mod cluster {
    use anyhow::{Result, bail};
    use caaps::experiment::{ExperimentConfig, Study};

    use super::Printer;

    /// The rank prefix of this process' error lines (empty off MPI).
    pub static RANK: std::sync::OnceLock<String> = std::sync::OnceLock::new();

    pub fn run(
        _cfg: ExperimentConfig,
        _force: bool,
        why: &str,
        _printer: &mut Printer,
        _f: impl FnOnce(&Study, &mut Printer) -> Result<()>,
    ) -> Result<()> {
        bail!(
            "{why} asks for the MPI evaluator, but this caaps was built without the `mpi` feature: rebuild with `cargo build --release --features mpi` (OpenMPI must be installed: scripts/setup-mpi.sh), or run the study without MPI"
        )
    }
}

/// `caaps zoo`: every set under `folder`, with its files' numbers and
/// sha256 checks; fails if any file does not match its manifest.
fn zoo(folder: &std::path::Path) -> Result<()> {
    use caaps::experiment::zoo::ZooSet;
    let sets = ZooSet::find(folder)?;
    if sets.is_empty() {
        anyhow::bail!(
            "{}: no model zoo set (a folder with a MANIFEST.toml) under it",
            folder.display()
        );
    }
    let mut bad = 0;
    for set in &sets {
        print!("{}", set.describe());
        if set.verify().is_err() {
            bad += 1;
        }
    }
    if bad > 0 {
        anyhow::bail!(
            "{bad} of {} sets have files that do not match their manifest",
            sets.len()
        );
    }
    println!("{} sets, every file as its manifest says", sets.len());
    Ok(())
}

fn rover(experiment: &str, config: Option<&std::path::Path>, out: &std::path::Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{elapsed_precise}] {bar:30} {pos}/{len} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut progress = |p: caaps::obks::experiments::Progress| {
        bar.set_length(p.total as u64);
        bar.set_position(p.done as u64);
        bar.set_message(p.stage.to_string());
    };
    let t = std::time::Instant::now();
    let files =
        caaps::obks::experiments::run_experiment_from_file(experiment, config, out, &mut progress)?;
    bar.finish_and_clear();
    println!(
        "[rover {experiment}] done in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    for f in files {
        println!("  {}", f.display());
    }
    Ok(())
}

fn envs() -> Result<()> {
    let reg = caaps::envs::registry();
    println!(
        "{:<26} {:>6}  {:<40} action space",
        "id", "limit", "observation space"
    );
    for spec in reg.specs() {
        let env = match (spec.make)() {
            Ok(env) => env,
            Err(e) => {
                println!("{:<26} cannot be built here: {e}", spec.id);
                continue;
            }
        };
        let limit = env
            .max_episode_steps()
            .map(|l| l.to_string())
            .unwrap_or_else(|| "-".into());
        println!(
            "{:<26} {:>6}  {:<40} {}",
            spec.id,
            limit,
            format!("Box({})", env.observation_space().flat_dim()),
            env.action_space()
        );
    }
    Ok(())
}

fn info(file: &std::path::Path, json: bool) -> Result<()> {
    let i =
        caaps::core::model::inspect(file).with_context(|| format!("reading {}", file.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&i)?);
        return Ok(());
    }
    println!("file:        {}", file.display());
    println!("kind:        {:?}", i.kind);
    println!(
        "shape:       {} -> {:?} -> {}",
        i.obs_dim, i.hidden, i.out_dim
    );
    println!("activation:  {}", i.activation);
    println!("head:        {}", i.head);
    println!("normaliser:  {}", i.normalizer);
    println!("parameters:  {}", i.num_params);
    println!("FLOPs/pass:  {}", i.flops);
    if let Some(e) = &i.meta.env_id {
        println!("env:         {e}");
    }
    if let Some(n) = &i.meta.name {
        println!("name:        {n}");
    }
    if let Some(c) = &i.meta.candidates {
        println!("candidates:  {}", c.join(", "));
    }
    if let Some(t) = &i.meta.trained_with {
        let fields = [
            ("trainer", t.trainer.clone()),
            ("env", t.env_id.clone()),
            ("seed", t.seed.map(|s| s.to_string())),
            ("teacher", t.teacher.clone()),
            (
                "settings",
                (!t.settings.is_null()).then(|| t.settings.to_string()),
            ),
        ];
        println!("trained with:");
        for (k, v) in fields {
            if let Some(v) = v {
                println!("  {k}: {v}");
            }
        }
    }
    for (k, v) in &i.meta.extra {
        println!("{k}: {v}");
    }
    Ok(())
}

/// Ctrl-C (SIGINT) and SIGTERM ask the run to stop: the trainer in
/// progress writes its checkpoint and the command exits with 128 + the
/// signal's number, telling how to resume. A second signal ends the process
/// at once.
fn install_stop_handlers() -> Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;
    let again = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        // Registered first, so it sees `again` as the previous signal left it.
        signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, Arc::clone(&again))?;
        signal_hook::flag::register(sig, Arc::clone(&again))?;
        signal_hook::flag::register_usize(sig, caaps::core::stop::flag(), sig as usize)?;
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    // A closed stdout (`caaps run ... | head`) ends the process quietly, as
    // it ends `cat`, instead of a panic in `println!`.
    sigpipe::reset();
    let result = install_stop_handlers().and_then(|()| command(Cli::parse()));
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => match caaps::core::stop::requested().or_else(|| {
            e.downcast_ref::<ExperimentError>()
                .and_then(ExperimentError::interrupted)
        }) {
            Some(sig) => {
                let rank = cluster::RANK.get().map_or("", String::as_str);
                eprintln!("caaps: {rank}{e:#}");
                eprintln!(
                    "caaps: stopped by {}; everything finished so far is kept. Run the same command again to resume.",
                    caaps::core::stop::signal_name(sig)
                );
                std::process::ExitCode::from((128 + sig).min(255) as u8)
            }
            None => {
                let rank = cluster::RANK.get().map_or("", String::as_str);
                eprintln!("{rank}Error: {e:?}");
                std::process::ExitCode::FAILURE
            }
        },
    }
}

fn command(cli: Cli) -> Result<()> {
    match cli.command {
        Some(Command::Envs) => envs(),
        Some(Command::Info { file, json }) => info(&file, json),
        Some(Command::Zoo {
            action: Some(ZooAction::Add { study, dest }),
            ..
        }) => {
            for set in caaps::experiment::zoo::ship(&study, &dest)? {
                print!("{}", set.describe());
            }
            Ok(())
        }
        Some(Command::Zoo {
            action: None,
            folder,
        }) => zoo(folder.as_deref().unwrap_or("models".as_ref())),
        Some(Command::Run(a)) => with_study(&a, |s, p| Ok(s.run(p)?)),
        Some(Command::TrainPolicies(a)) => with_study(&a, |s, p| {
            s.train_policies(p)?;
            Ok(())
        }),
        Some(Command::TrainSelector(a)) => with_study(&a, |s, p| Ok(s.train_selectors(p)?)),
        Some(Command::Evaluate(a)) => with_study(&a, |s, p| {
            s.evaluate(p)?;
            Ok(())
        }),
        Some(Command::Report(a)) => with_study(&a, |s, p| Ok(s.report(p)?)),
        Some(Command::Rover {
            experiment,
            config,
            out,
        }) => rover(&experiment, config.as_deref(), &out),
        None => {
            println!(
                "caaps: no command given, running the main job (the embedded Pendulum study; `caaps --help` lists the commands)"
            );
            let args = StudyArgs {
                config: None,
                force: false,
                out: None,
                quiet: false,
                mpi: false,
            };
            with_study(&args, |s, p| Ok(s.run(p)?))
        }
    }
}
