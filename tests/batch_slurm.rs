//! The shipped Slurm job array (`docs/slurm/batch.sbatch`) on a real single-node cluster (Debian's
//! slurm-wlm with munge, started by `.ci/slurm-up`): the small shoot of tests/batch_shoot goes
//! through one array task per take and the dependent merge job, every task completes, the merged
//! summary has every take ok, and each take's outputs are byte for byte those of one `skelcap
//! batch` run (markers.csv, joints.csv, motion.bvh, markers.c3d; report.json without timings).
//!
//! Skipped with a message when no cluster answers (no `sbatch`, or `scontrol ping` finds no
//! controller); a failure instead under SKELCAP_REQUIRE_SLURM=1, which `.ci/run` sets once
//! `.ci/slurm-up` has the node up.

mod batch_shoot;
mod cli;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use batch_shoot::{small_shoot, CAPTURE_TAKES};
use cli::{output_digest, read_json};

/// How long the array and the merge may take on a loaded 2-core machine (they need ~10 s alone).
const TIMEOUT: Duration = Duration::from_secs(900);

/// Whether a Slurm controller answers; else why not.
fn cluster() -> Result<(), String> {
    let ping = Command::new("scontrol").arg("ping").output().map_err(|e| format!("no scontrol ({e})"))?;
    let text = String::from_utf8_lossy(&ping.stdout);
    if Command::new("sbatch").arg("--version").output().is_err() {
        return Err("no sbatch".into());
    }
    if text.contains("is UP") {
        Ok(())
    } else {
        Err(format!("no controller answers: {}", text.trim()))
    }
}

fn run(program: &str, args: &[&str]) -> String {
    let out = Command::new(program).args(args).output().unwrap_or_else(|e| panic!("{program}: {e}"));
    assert!(out.status.success(), "{program} {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `scontrol show job ID` as (JobState, ExitCode) per job (one per array task).
fn job_states(id: &str) -> Vec<(String, String)> {
    let text = run("scontrol", &["show", "job", id]);
    let field = |block: &str, key: &str| block.split_whitespace().find_map(|w| w.strip_prefix(key).map(str::to_string)).unwrap_or_default();
    text.split("\n\n").filter(|b| b.contains("JobId=")).map(|b| (field(b, "JobState="), field(b, "ExitCode="))).collect()
}

#[test]
fn the_slurm_job_array_writes_what_one_batch_run_writes() {
    if let Err(why) = cluster() {
        assert!(std::env::var_os("SKELCAP_REQUIRE_SLURM").is_none(), "SKELCAP_REQUIRE_SLURM is set but {why}");
        eprintln!("skipping the Slurm test: {why} (.ci/slurm-up starts a single-node cluster)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let Some(shoot) = small_shoot(dir.path()) else { return };
    let (shoot, local, slurm) = (shoot.to_str().unwrap(), dir.path().join("local"), dir.path().join("slurm"));
    run(env!("CARGO_BIN_EXE_skelcap"), &["batch", shoot, "--out-dir", local.to_str().unwrap()]);

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/slurm/batch.sbatch");
    let submitted = Command::new("bash")
        .arg(&script)
        .args([shoot, slurm.to_str().unwrap()])
        .env("SKELCAP", env!("CARGO_BIN_EXE_skelcap"))
        .output()
        .unwrap();
    assert!(submitted.status.success(), "submitting: {}", String::from_utf8_lossy(&submitted.stderr));
    let ids = String::from_utf8_lossy(&submitted.stdout).split_whitespace().map(str::to_string).collect::<Vec<_>>();
    let [array, merge] = ids.as_slice() else { panic!("expected the array's and the merge job's ids, got {ids:?}") };
    let start = Instant::now();
    loop {
        let queued = run("squeue", &["-h", "-j", &format!("{array},{merge}"), "-o", "%i %T"]);
        if queued.trim().is_empty() {
            break;
        }
        if start.elapsed() > TIMEOUT {
            let _ = Command::new("scancel").args([array.as_str(), merge.as_str()]).status();
            panic!("the jobs did not finish within {TIMEOUT:?}: {queued}");
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    eprintln!("the array and the merge finished in {:.1} s", start.elapsed().as_secs_f64());

    let tasks = job_states(array);
    assert_eq!(tasks.len(), 1 + CAPTURE_TAKES.len(), "one task per take: {tasks:?}");
    assert!(tasks.iter().all(|(state, code)| state == "COMPLETED" && code == "0:0"), "{tasks:?}");
    assert_eq!(job_states(merge), [("COMPLETED".to_string(), "0:0".to_string())]);
    let summary = read_json(&slurm.join("summary.json"));
    assert_eq!((summary["ok"].as_u64(), summary["failed"].as_u64()), (Some(4), Some(0)), "{summary}");
    for take in ["gym"].into_iter().chain(CAPTURE_TAKES) {
        assert!(slurm.join(take).join("batch.json").is_file(), "{take} done");
        assert_eq!(output_digest(&slurm.join(take)), output_digest(&local.join(take)), "{take}: the job's outputs are batch's");
    }
}
