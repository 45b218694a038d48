//! The engine knows nothing of the GUI: no file under src/engine may use egui, eframe, wgpu or rfd,
//! so that it can become its own crate with one `git mv`.

#[test]
fn engine_sources_do_not_use_gui_crates() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src/engine");
    let mut offenders = Vec::new();
    let mut stack = vec![root];
    let mut files = 0;
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                files += 1;
                let text = std::fs::read_to_string(&path).unwrap();
                for (n, line) in text.lines().enumerate() {
                    let code = line.split("//").next().unwrap_or("");
                    for gui in ["egui", "eframe", "wgpu", "rfd::", "use rfd"] {
                        if code.contains(gui) {
                            offenders.push(format!("{}:{}: {}", path.display(), n + 1, line.trim()));
                        }
                    }
                }
            }
        }
    }
    assert!(files >= 10, "found only {files} engine sources");
    assert!(offenders.is_empty(), "GUI crates used in the engine:\n{}", offenders.join("\n"));
}
