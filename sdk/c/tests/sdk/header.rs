//! `include/hilrig.h` is what cbindgen makes of the crate with `cbindgen.toml`. Fails when the
//! committed header has drifted; `HILRIG_BLESS=1 cargo test -p hilrig-board-sdk --test sdk header`
//! rewrites it.

use std::path::Path;

#[test]
fn committed_header_matches_the_source() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(dir.join("src/lib.rs"))
        .generate()
        .expect("cbindgen could not generate the header");
    let mut generated = Vec::new();
    bindings.write(&mut generated);
    let path = dir.join("include/hilrig.h");
    if std::env::var_os("HILRIG_BLESS").is_some() {
        std::fs::write(&path, &generated).expect("writing include/hilrig.h");
        return;
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{} differs from what the source gives; regenerate it with\n  \
         HILRIG_BLESS=1 cargo test -p hilrig-board-sdk --test sdk header\nand commit it",
        path.display()
    );
}
