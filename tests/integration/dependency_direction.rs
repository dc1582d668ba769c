//! The sibling crates depend on `pbvs_core` only (STYLE.md §3); the smoother on core and the
//! estimators.

/// The `pbvs_*` dependencies a manifest names.
fn internal_dependencies(crate_dir: &str) -> Vec<String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let manifest = std::fs::read_to_string(root.join(crate_dir).join("Cargo.toml")).unwrap();
    manifest
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("pbvs_"))
        .map(|l| l.split(['.', ' ', '=']).next().unwrap().to_owned())
        .collect()
}

#[test]
fn siblings_depend_on_core_only() {
    for sibling in ["estimators", "control", "plants", "datasets"] {
        let internal = internal_dependencies(sibling);
        assert!(!internal.is_empty(), "{sibling} must at least use pbvs_core");
        assert!(internal.iter().all(|d| d == "pbvs_core"), "{sibling} depends on {internal:?}");
    }
    // The batch smoother sits one layer up: it starts from the estimators' per-frame poses.
    assert_eq!(internal_dependencies("smoother"), ["pbvs_core", "pbvs_estimators"]);
    assert!(internal_dependencies("core").is_empty(), "core depends on no pbvs crate");
}
