//! Every `shaders/*.wgsl` parses and validates with naga (the copy wgpu uses), so a broken shader
//! fails CI even where no GPU exists.

use std::path::Path;

#[test]
fn every_wgsl_shader_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut checked = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "wgsl") {
            let source = std::fs::read_to_string(&path).unwrap();
            let module =
                naga::front::wgsl::parse_str(&source).unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&source)));
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
                .validate(&module)
                .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&source)));
            let entry_points: Vec<String> = module.entry_points.iter().map(|e| e.name.clone()).collect();
            checked.push((path.file_name().unwrap().to_string_lossy().to_string(), entry_points));
        }
    }
    checked.sort();
    // The renderer names these entry points; losing one must fail here, not at run time.
    assert_eq!(
        checked,
        vec![
            ("composite.wgsl".to_string(), vec!["vs_fullscreen".to_string(), "fs_composite".to_string()]),
            ("scene.wgsl".to_string(), ["vs_sphere", "vs_cylinder", "fs_shaded", "vs_line", "fs_line"].map(String::from).to_vec()),
        ]
    );
}
