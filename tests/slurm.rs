//! SLURM for real: a one-node SLURM (munged, slurmctld, slurmd on 127.0.0.1, started by
//! the test: tests/support/slurm.rs) runs `scripts/slurm/deepga-cluster.sbatch` submitted
//! with `sbatch`, and every run it makes equals the local one bit for bit (the log without
//! its timing columns, every elite, eval.json): a study; a study stopped by SIGINT to the
//! batch shell (what `--signal=B:INT@N` sends before the time limit) that requeues itself
//! and resumes; a train job stopped early and resumed by the next job.
#[path = "support/run.rs"]
mod run_support;
#[path = "support/slurm.rs"]
mod slurm_support;

use run_support::{outcome, tempdir, BIN};
use slurm_support::SlurmCluster;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

const REPO: &str = env!("CARGO_MANIFEST_DIR");

/// One cluster at a time: each one's node offers all of this machine's CPUs.
static SERIAL: Mutex<()> = Mutex::new(());

/// How long a job of these tiny runs may take on a loaded 2-core machine.
const JOB_TIMEOUT: Duration = Duration::from_secs(900);

const SET: [&str; 10] = [
    "ga.population=4",
    "ga.truncation=2",
    "ga.elite_candidates=2",
    "ga.validation_episodes=2",
    "ga.frame_budget=0",
    "ga.max_generations=3",
    "ga.final_eval_episodes=2",
    "ga.threads=1",
    "env.train_frame_cap=300",
    "env.eval_frame_cap=300",
];

/// The four runs of the plan: frostbite x {standard, rs} x seeds {1, 2}.
const RUNS: [&str; 4] = [
    "standard/frostbite-standard-seed-1",
    "standard/frostbite-standard-seed-2",
    "rs/frostbite-rs-seed-1",
    "rs/frostbite-rs-seed-2",
];

/// Writes the plan into `dir` (results in `dir/results`); returns its path.
fn write_plan(dir: &Path) -> PathBuf {
    let set: Vec<String> = SET.iter().map(|s| format!("{s:?}")).collect();
    let plan = format!(
        "results = {:?}\ngames = [\"frostbite\"]\nseeds = [1, 2]\nset = [{}]\n\n\
         [[variant]]\nname = \"standard\"\n\n\
         [[variant]]\nname = \"rs\"\nset = [\"ga.algorithm=\\\"random_search\\\"\"]\n",
        dir.join("results").display().to_string(),
        set.join(", ")
    );
    let path = dir.join("plan.toml");
    std::fs::write(&path, plan).unwrap();
    path
}

/// The reference: `deepga study PLAN` on this machine's threads.
fn local_study(tag: &str) -> PathBuf {
    let dir = tempdir(tag);
    let plan = write_plan(&dir);
    let out = Command::new(BIN)
        .args(["study", "--quiet"])
        .arg(&plan)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir.join("results/frostbite")
}

/// `sbatch` of the script on one node with all its CPUs; Redis on a free port with its
/// password file in `dir/redis` (so nothing is written into the repository).
fn submit(cluster: &SlurmCluster, dir: &Path, script_args: &[&str]) -> u64 {
    let (_, cpus) = cluster.node();
    let output = format!("--output={}/job-%j.out", dir.display());
    let cpus = format!("--cpus-per-task={cpus}");
    let script = format!("{REPO}/scripts/slurm/deepga-cluster.sbatch");
    let mut args = vec![
        "--nodes=1",
        cpus.as_str(),
        "--time=30",
        output.as_str(),
        script.as_str(),
    ];
    args.extend_from_slice(script_args);
    let port = slurm_support::free_port().to_string();
    let redis_dir = dir.join("redis").display().to_string();
    cluster.sbatch(
        &args,
        &[
            ("DEEPGA_REPO", REPO),
            ("DEEPGA_BIN", BIN),
            ("DEEPGA_REDIS_DIR", &redis_dir),
            ("DEEPGA_REDIS_PORT", &port),
        ],
    )
}

fn job_output(dir: &Path, job: u64) -> String {
    std::fs::read_to_string(dir.join(format!("job-{job}.out"))).unwrap_or_default()
}

/// Asserts that the job completed with status 0; returns its output.
fn assert_completed(cluster: &SlurmCluster, dir: &Path, job: u64) -> String {
    let info = cluster.wait_final(job, JOB_TIMEOUT);
    let out = job_output(dir, job);
    assert_eq!(
        (info.state.as_str(), info.exit_code.as_str()),
        ("COMPLETED", "0:0"),
        "job {job}: {info:?}; its output:\n{out}\nslurmd's log:\n{}",
        cluster.log_tail("slurmd.log")
    );
    out
}

/// Redis was stopped by the script (nothing listens on its port any more).
fn assert_redis_stopped(dir: &Path) {
    let pid = dir.join("redis/redis.pid");
    assert!(
        !pid.exists(),
        "{} is left: the job did not stop its redis-server",
        pid.display()
    );
}

/// Removes a passed test's folders (a failed one keeps them to be looked at).
fn remove(dirs: &[&Path]) {
    for d in dirs {
        let _ = std::fs::remove_dir_all(d);
    }
}

fn study_on_slurm(tag: &str) -> (PathBuf, PathBuf) {
    let dir = tempdir(tag);
    let plan = write_plan(&dir);
    (dir, plan)
}

#[test]
fn a_study_submitted_with_sbatch_equals_the_local_study() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let local = local_study("study-local");
    let cluster = SlurmCluster::start();
    let (dir, plan) = study_on_slurm("study");
    let p = plan.display().to_string();
    let job = submit(&cluster, &dir, &["study", &p, "--quiet"]);
    let out = assert_completed(&cluster, &dir, job);
    assert!(out.contains("master exited with status 0"), "{out}");
    assert!(!out.contains("requeue"), "{out}");
    for run in RUNS {
        assert_eq!(
            outcome(&local.join(run)),
            outcome(&dir.join("results/frostbite").join(run)),
            "{run}"
        );
    }
    assert!(dir.join("results/report/table.csv").is_file(), "{out}");
    assert_redis_stopped(&dir);
    remove(&[&dir, local.parent().unwrap().parent().unwrap()]);
}

#[test]
fn a_study_stopped_by_sigint_before_the_time_limit_requeues_and_equals_the_local_study() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let local = local_study("signal-local");
    let cluster = SlurmCluster::start();
    let (dir, plan) = study_on_slurm("signal");
    let p = plan.display().to_string();
    let job = submit(&cluster, &dir, &["study", &p, "--quiet"]);
    // Mid-run: once the first run has its first checkpoint, SIGINT to the batch shell only,
    // as `#SBATCH --signal=B:INT@900` sends it before the time limit.
    let first = dir.join("results/frostbite").join(RUNS[0]);
    let t = std::time::Instant::now();
    while !first.join("checkpoint.json").exists() {
        let info = cluster.job(job);
        assert!(
            !info.is_final() && t.elapsed() < JOB_TIMEOUT,
            "no checkpoint from job {job} ({info:?}); its output:\n{}",
            job_output(&dir, job)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    cluster.scancel(&["--batch", "--signal=INT", &job.to_string()]);
    // The script stops the master at its checkpoint and requeues the job.
    let info = cluster.wait_job(job, JOB_TIMEOUT, |j| {
        j.restarts >= 1 && j.state == "PENDING"
    });
    let out = job_output(&dir, job);
    assert_eq!(info.restarts, 1, "{out}");
    assert!(out.contains("requeueing job"), "{out}");
    assert!(out.contains("master exited with status 0"), "{out}");
    let finished = RUNS
        .iter()
        .filter(|r| {
            dir.join("results/frostbite")
                .join(r)
                .join("eval.json")
                .exists()
        })
        .count();
    assert!(
        finished < RUNS.len(),
        "the study ended before the stop:\n{out}"
    );
    assert_redis_stopped(&dir);
    // A requeued job is held until its first start's job credential expires (about two
    // minutes): slurmd refuses to launch a job id it has just killed before then ("Job N
    // already killed, do not launch batch job", which failed this test when it forced
    // `StartTime=now`). So the test waits for SLURM's own restart, as a user's job would.
    let out = assert_completed(&cluster, &dir, job);
    assert!(out.contains("(restart 1)"), "{out}");
    for run in RUNS {
        assert_eq!(
            outcome(&local.join(run)),
            outcome(&dir.join("results/frostbite").join(run)),
            "{run}"
        );
    }
    assert_redis_stopped(&dir);
    remove(&[&dir, local.parent().unwrap().parent().unwrap()]);
}

#[test]
fn a_train_job_on_an_existing_run_folder_resumes_it() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempdir("train");
    let config = dir.join("config.toml");
    std::fs::write(&config, deepga::config::DEFAULT_CONFIG).unwrap();
    let c = config.display().to_string();
    let sets: Vec<String> = SET
        .iter()
        .flat_map(|s| ["--set".into(), s.to_string()])
        .collect();
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();

    // The reference, trained locally to the end.
    let local = dir.join("local");
    let l = local.display().to_string();
    let mut args = vec!["train", "--quiet", "--run-dir", &l, &c];
    args.extend(&sets);
    let st = Command::new(BIN).args(&args).output().unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );

    let cluster = SlurmCluster::start();
    let run = dir.join("run");
    let r = run.display().to_string();
    // Job 1 trains one generation; job 2 (the same command without --stop-after) resumes.
    let mut first = vec!["train", &c, &r, "--quiet", "--stop-after", "1"];
    first.extend(&sets);
    let job = submit(&cluster, &dir, &first);
    assert_completed(&cluster, &dir, job);
    assert!(run.join("checkpoint.json").is_file());
    assert!(!run.join("eval.json").exists());
    let mut again = vec!["train", &c, &r, "--quiet"];
    again.extend(&sets);
    let job = submit(&cluster, &dir, &again);
    let out = assert_completed(&cluster, &dir, job);
    assert!(out.contains(&format!("resume {r}")), "{out}");
    assert!(out.contains("not passed on: --set"), "{out}");
    assert_eq!(outcome(&local), outcome(&run));
    // A finished run: the next job ends at once without touching it.
    let job = submit(&cluster, &dir, &again);
    let out = assert_completed(&cluster, &dir, job);
    assert!(out.contains("is finished"), "{out}");
    assert_eq!(outcome(&local), outcome(&run));
    assert_redis_stopped(&dir);
    remove(&[&dir]);
}
