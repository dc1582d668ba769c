//! The sibling crates depend on `pbvs_core` only (STYLE.md §3); the smoother on core and the
//! estimators.

#[test]
fn siblings_depend_on_core_only() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    for sibling in ["estimators", "control", "plants", "datasets"] {
        let manifest = std::fs::read_to_string(root.join(sibling).join("Cargo.toml")).unwrap();
        let internal: Vec<&str> = manifest
            .lines()
            .map(str::trim)
            .filter(|l| l.starts_with("pbvs_"))
            .map(|l| l.split(['.', ' ', '=']).next().unwrap())
            .collect();
        assert!(!internal.is_empty(), "{sibling} must at least use pbvs_core");
        assert!(internal.iter().all(|d| *d == "pbvs_core"), "{sibling} depends on {internal:?}");
    }
    // The batch smoother sits one layer up: it starts from the estimators' per-frame poses.
    let smoother = std::fs::read_to_string(root.join("smoother/Cargo.toml")).unwrap();
    let internal: Vec<&str> = smoother
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("pbvs_"))
        .map(|l| l.split(['.', ' ', '=']).next().unwrap())
        .collect();
    assert_eq!(internal, ["pbvs_core", "pbvs_estimators"], "smoother depends on {internal:?}");
    let core = std::fs::read_to_string(root.join("core/Cargo.toml")).unwrap();
    assert!(!core.lines().any(|l| l.trim().starts_with("pbvs_")), "core depends on no pbvs crate");
}
