//! The commands' progress bar and `--bvh-units`, through the real binary on the fast routine's
//! take. Under a pseudo-terminal (util-linux `script`) `capture` draws its stages with frames/s
//! and the time left on stderr; with stderr a pipe it writes nothing there. `--bvh-units m|cm|mm`
//! scales motion.bvh and nothing else.

mod cli;
use cli::{simulate_fast_take, skelcap};

use std::process::Command;

#[test]
fn capture_shows_progress_on_a_terminal_only_and_scales_the_bvh() {
    let dir = tempfile::tempdir().unwrap();
    let Some(()) = simulate_fast_take(dir.path()) else { return };
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let bin = env!("CARGO_BIN_EXE_skelcap");
    let capture = |out: &str, units: &str| {
        vec![
            "capture".to_string(),
            p("take"),
            "--subject".into(),
            p("truth/subject.json"),
            "--out-dir".into(),
            p(out),
            "--bvh-units".into(),
            units.into(),
        ]
    };

    // stderr a pipe: not a byte of progress.
    let piped = Command::new(bin).args(capture("cm", "cm")).output().unwrap();
    assert!(piped.status.success(), "{}", String::from_utf8_lossy(&piped.stderr));
    assert_eq!(String::from_utf8_lossy(&piped.stderr), "", "no progress when stderr is not a terminal");

    // A pseudo-terminal: the bar, its stages, frames/s and time left.
    let command_line = capture("tty", "mm").join(" ");
    match Command::new("script").args(["-q", "-e", "-c", &format!("{bin} {command_line}"), "/dev/null"]).output() {
        Ok(tty) if tty.status.success() => {
            let screen = String::from_utf8_lossy(&tty.stdout);
            for expected in ["capturing", "tracking (the baseline)", "/748, ", " frames/s, ", " left"] {
                assert!(screen.contains(expected), "`{expected}` not drawn on the terminal: {screen}");
            }
            let last_bar = screen.split(['\r', '\n']).rfind(|l| l.ends_with(" left")).unwrap_or_default();
            eprintln!("on a terminal, the last bar drawn: {}", last_bar.replace("\x1b[2K", "").trim());
        }
        other => eprintln!("skipping the terminal check: util-linux `script` did not run ({other:?})"),
    }

    // The root's first position channels in m, cm and mm: one position at three scales.
    skelcap(&capture("m", "m").iter().map(String::as_str).collect::<Vec<_>>());
    let root = |out: &str| -> Vec<f64> {
        let text = std::fs::read_to_string(dir.path().join(out).join("motion.bvh")).unwrap();
        let first = text.lines().skip_while(|l| !l.starts_with("Frame Time")).nth(1).unwrap().to_string();
        first.split_whitespace().take(3).map(|v| v.parse().unwrap()).collect()
    };
    let (m, cm) = (root("m"), root("cm"));
    for k in 0..3 {
        assert!((m[k] * 100.0 - cm[k]).abs() < 1e-4, "root channel {k}: {} m vs {} cm", m[k], cm[k]);
    }
    if dir.path().join("tty/motion.bvh").exists() {
        let mm = root("tty");
        assert!((0..3).all(|k| (mm[k] - cm[k] * 10.0).abs() < 1e-3), "{mm:?} mm vs {cm:?} cm");
    }
    assert!(cm[1] > 80.0 && cm[1] < 110.0, "the root stands {} cm above the floor (Y up)", cm[1]);
    // Only motion.bvh depends on the unit.
    for file in ["markers.csv", "joints.csv", "markers.c3d", "markers.trc"] {
        assert_eq!(
            std::fs::read(dir.path().join("m").join(file)).unwrap(),
            std::fs::read(dir.path().join("cm").join(file)).unwrap(),
            "{file}"
        );
    }
    let bad = Command::new(bin).args(capture("bad", "in")).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&bad.stderr),
        "skelcap: error: invalid value 'in' for '--bvh-units <m|cm|mm>': `in` is not a BVH unit (m, cm or mm) (see skelcap --help)\n"
    );
    assert!(!dir.path().join("bad").exists());
}
