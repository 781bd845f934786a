//! The Rust twins of glsl/shared/types.glsl have the layout glslang gave the
//! GLSL structs (reflected from the SPIR-V of glsl/probe/layout.comp).

#[test]
fn rust_and_glsl_struct_layouts_agree() {
    let probe = topocast::gpu::shaders::find("probe/layout").expect("probe shader in the manifest");
    let reflected = probe.reflect_with(&[]).expect("reflect probe");
    for (name, size, members) in topocast::gpu::types::layouts() {
        let glsl = reflected
            .structs
            .iter()
            .find(|s| s.name == name)
            .unwrap_or_else(|| panic!("struct {name} not reflected"));
        assert_eq!(glsl.size as usize, size, "size of {name}");
        assert_eq!(glsl.members.len(), members.len(), "member count of {name}");
        for ((gname, goff), (rname, roff)) in glsl.members.iter().zip(&members) {
            assert_eq!(gname, rname, "member order of {name}");
            assert_eq!(*goff as usize, *roff, "offset of {name}.{rname}");
        }
    }
}

#[test]
fn manifest_reflects_workgroups_bindings_and_shared_memory() {
    let scan = topocast::gpu::shaders::find("scan/scan_blocks").unwrap();
    assert_eq!(scan.workgroup_size, [256, 1, 1]);
    assert_eq!(scan.bindings.len(), 3);
    assert_eq!(scan.push_constant_bytes, 4);
    // 128 uvec4 subgroup totals and the workgroup total in
    // glsl/shared/subgroup_scan.glsl.
    assert_eq!(scan.shared_bytes, 129 * 16);
    // The sort's default specialization: 8-bit digits, 8 subgroups.
    let hist = topocast::gpu::shaders::find("sort/histogram").unwrap();
    assert_eq!(hist.shared_bytes, 256 * 4);
    let scatter = topocast::gpu::shaders::find("sort/scatter").unwrap();
    assert_eq!(scatter.shared_bytes, 8 * 256 * 4);
    let raycast = topocast::gpu::shaders::find("raycast/basic").unwrap();
    assert_eq!(raycast.workgroup_size, [8, 8, 1]);
    assert_eq!(raycast.bindings.len(), 14);
    assert!(topocast::gpu::shaders::MANIFEST_JSON.contains("\"raycast/basic\""));
}
