//! include/sandlash.h is what cbindgen generates from this crate today: the committed
//! header is compared with a fresh generation (run with SANDLASH_WRITE_HEADER=1 to
//! rewrite it after changing the API).

use std::path::PathBuf;

#[test]
fn the_committed_header_is_a_fresh_generation() {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let header = crate_dir.join("../../include/sandlash.h");
    let config = cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let mut fresh = Vec::new();
    cbindgen::Builder::new()
        .with_crate(&crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen could not generate the header")
        .write(&mut fresh);
    let fresh = String::from_utf8(fresh).expect("the header is UTF-8");
    if std::env::var_os("SANDLASH_WRITE_HEADER").is_some() {
        std::fs::write(&header, &fresh).expect("write include/sandlash.h");
        return;
    }
    let committed = std::fs::read_to_string(&header).unwrap_or_default();
    assert!(
        committed == fresh,
        "include/sandlash.h differs from what cbindgen generates from crates/sandlash-ffi/src/lib.rs: \
         regenerate it with `SANDLASH_WRITE_HEADER=1 cargo test -p sandlash-ffi --test header`"
    );
}
