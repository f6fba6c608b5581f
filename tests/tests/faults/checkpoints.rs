//! Checkpoints of runs started by hand, and faults of the checkpoint itself (RELIABILITY.md):
//! a run whose coordinator was killed resumes by hand (`coordinator run --resume`, `agent
//! --resume`) byte-identical to an undisturbed run; a checkpoint that fails its checksum, or is
//! of another run or scenario, is refused with an error that names the file; a full disk
//! during a checkpoint and a checkpoint directory that cannot be written stop the run with an
//! error naming the file and the agent; `--restarts` with `--no-preflight` is refused.

use dptco_tests::*;
use std::path::{Path, PathBuf};
use std::time::Duration;

const IDS: [u32; 6] = [1, 2, 3, 4, 5, 6];
const LIMIT: Duration = Duration::from_secs(240);

/// Example 2 (a run of a few seconds), checkpoints every 40 ticks.
fn example2() -> PathBuf {
    scenario("paper-example2")
}

/// The processes of a run started by hand, with `extra` flags each.
fn start_by_hand(dir: &Path, out: &Path, run: &str, extra: &[&str]) -> (Proc, Vec<Proc>) {
    let coordinator = Proc::spawn(coordinator_command(dir, out, run, &Link::Iceoryx2, extra));
    wait_ready(&coordinator);
    let agents = IDS
        .iter()
        .map(|&id| Proc::spawn(agent_command(dir, out, run, id, &Link::Iceoryx2, extra)))
        .collect();
    (coordinator, agents)
}

/// Waits for every process; returns their exit codes and stderr, coordinator first.
fn finish_all(coordinator: &mut Proc, agents: &mut [Proc]) -> Vec<(Option<i32>, String)> {
    let mut out = vec![];
    let (status, stderr) = coordinator.finish(LIMIT, "coordinator");
    out.push((status.code(), stderr));
    for a in agents {
        let (status, stderr) = a.finish(LIMIT, "agent");
        out.push((status.code(), stderr));
    }
    out
}

/// `coordinator run --resume` (or `agent --resume --id ID`) alone, with `extra`: its exit
/// code and stderr.
fn resume_alone(
    dir: &Path,
    out: &Path,
    run: &str,
    agent: Option<u32>,
    extra: &[&str],
) -> (Option<i32>, String) {
    let mut flags = vec!["--resume", "--checkpoint-every", "40"];
    flags.extend_from_slice(extra);
    let command = match agent {
        None => coordinator_command(dir, out, run, &Link::Iceoryx2, &flags),
        Some(id) => agent_command(dir, out, run, id, &Link::Iceoryx2, &flags),
    };
    let mut p = Proc::spawn(command);
    let (status, stderr) = p.finish(LIMIT, "resume");
    (status.code(), stderr)
}

#[test]
fn a_run_stopped_by_a_fault_resumes_by_hand_byte_identical_and_refuses_foreign_checkpoints() {
    let _serial = serial();
    let dir = example2();
    let reference = scratch("ckpt-reference");
    let o = launch(&dir, &reference, &run_id("ckref"), &["--restarts", "0"]);
    assert!(o.status.success(), "{}", stderr_of(&o));
    let out = scratch("ckpt-by-hand");
    let run = run_id("ckhand");
    let _guard = RunGuard(run.clone());
    let every = ["--checkpoint-every", "40"];
    let (mut coordinator, mut agents) = start_by_hand(&dir, &out, &run, &every);
    coordinator.wait_for_rows(&out, 1, 1500, LIMIT);
    signal(coordinator.pid(), libc::SIGKILL);
    for (code, stderr) in finish_all(&mut coordinator, &mut agents).iter().skip(1) {
        assert_eq!(
            *code,
            Some(1),
            "an agent exits with 1 at the coordinator's loss: {stderr}"
        );
    }
    // What `coordinator clean` does after a crash.
    dptco_iox::cleanup_run(&run).unwrap();
    let ckpt = out.join("checkpoints");
    let global = std::fs::read_to_string(ckpt.join("global")).unwrap();
    let ticks: u64 = global.split_whitespace().last().unwrap().parse().unwrap();
    assert!(ticks >= 1500 - 40 && ticks.is_multiple_of(40), "{global}");

    // Another run's checkpoints, and those of another scenario, are refused.
    let (code, stderr) = resume_alone(&dir, &out, "someotherrun", None, &[]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("not of run \"someotherrun\""), "{stderr}");
    let (code, stderr) = resume_alone(&dir, &out, &run, None, &["--eps", "0.5"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("of another scenario"), "{stderr}");
    // A flipped bit in agent 3's checkpoint: refused, naming the file.
    let file = ckpt.join(format!("agent-3.{ticks}.ckpt"));
    let good = std::fs::read(&file).unwrap();
    let mut bad = good.clone();
    bad[good.len() / 2] ^= 0x10;
    std::fs::write(&file, &bad).unwrap();
    let (code, stderr) = resume_alone(&dir, &out, &run, Some(3), &[]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("checksum") && stderr.contains(&format!("agent-3.{ticks}.ckpt")),
        "{stderr}"
    );
    std::fs::write(&file, &good).unwrap();
    assert_nothing_left(&run, "after the refusals");

    // Every process resumes by hand, and the run completes as if nothing had happened.
    let resume = ["--checkpoint-every", "40", "--resume"];
    let (mut coordinator, mut agents) = start_by_hand(&dir, &out, &run, &resume);
    for (code, stderr) in finish_all(&mut coordinator, &mut agents) {
        assert_eq!(code, Some(0), "{stderr}");
    }
    for id in IDS {
        let name = format!("agent-{id}.csv");
        assert!(
            std::fs::read(reference.join(&name)).unwrap()
                == std::fs::read(out.join(&name)).unwrap(),
            "{name} differs"
        );
    }
    assert!(!ckpt.exists(), "a completed run removes its checkpoints");
    dptco_iox::cleanup_run(&run).unwrap();
    assert_nothing_left(&run, "after the resumed run");
}

/// A tmpfs of `size` mounted at `at` for as long as it lives.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(at: &Path, size: &str) -> SmallDisk {
        std::fs::create_dir_all(at).unwrap();
        let o = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "dptco-test"])
            .arg(at)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "mount: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        SmallDisk(at.to_path_buf())
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_during_a_checkpoint_stops_the_run_naming_the_file() {
    let _serial = serial();
    let out = scratch("ckpt-full-disk");
    // Room for the checkpoints of a few boundaries (each small file takes a 4 KiB page), not
    // for the coordinator's tick log of the whole run.
    let _disk = SmallDisk::mount(&out.join("checkpoints"), "96k");
    let run = run_id("ckfull");
    let o = launch(&example2(), &out, &run, &["--checkpoint-every", "5"]);
    assert!(!o.status.success());
    let stderr = stderr_of(&o);
    assert!(stderr.contains("No space left on device"), "{stderr}");
    assert!(
        stderr.contains("cannot write the checkpoint after"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("after 0 ticks"),
        "it fails mid-run: {stderr}"
    );
    // The file named is one of the run's checkpoint files (an agent's, the coordinator's, its
    // tick log or the global record, whichever filled the disk).
    assert!(stderr.contains("/checkpoints/"), "{stderr}");
    // A full disk stays full: the run is not restarted.
    let s = summary(&out);
    assert!(
        s["restarts"].as_array().unwrap().is_empty(),
        "{}",
        s["restarts"]
    );
    assert_nothing_left(&run, "full disk");
}

#[test]
fn a_checkpoint_directory_that_cannot_be_written_stops_the_run_at_start() {
    let _serial = serial();
    let out = scratch("ckpt-not-a-directory");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("checkpoints"), "not a directory").unwrap();
    let run = run_id("cknodir");
    let o = launch(&example2(), &out, &run, &[]);
    assert!(!o.status.success());
    let stderr = stderr_of(&o);
    assert!(stderr.contains("checkpoints"), "{stderr}");
    assert!(
        stderr.contains("cannot write the checkpoint after 0 ticks"),
        "{stderr}"
    );
    assert_nothing_left(&run, "unwritable checkpoint directory");
}

#[test]
fn restarts_need_the_preflight() {
    let out = scratch("ckpt-no-preflight");
    let o = launch(
        &example2(),
        &out,
        &run_id("cknopre"),
        &["--no-preflight", "--restarts", "2"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr_of(&o));
    assert!(
        stderr_of(&o).contains("--no-preflight"),
        "{}",
        stderr_of(&o)
    );
}
