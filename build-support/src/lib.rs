//! `acrnav-build`: shared code of the build scripts of the crates that link libtorch (learner,
//! learner-service, actor-worker, cli).
//!
//! # Layout
//! - [`libtorch_rpath`]: adds an rpath to the libtorch libraries, so that the crate's binaries and
//!   test binaries run without `LD_LIBRARY_PATH`.

/// Prints the cargo directives that add an rpath to the folder of `$LIBTORCH/lib/libtorch_cpu.so`
/// (LIBTORCH comes from `.cargo/config.toml`, laid out by `scripts/setup.sh`). Call it from a
/// build script's `main`.
pub fn libtorch_rpath() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    let Ok(dir) = std::env::var("LIBTORCH") else {
        return;
    };
    let lib = std::path::Path::new(&dir)
        .join("lib")
        .join("libtorch_cpu.so");
    // The layout holds symlinks into the wheel; its own RUNPATH ($ORIGIN) resolves from the real folder.
    if let Some(parent) = std::fs::canonicalize(&lib)
        .ok()
        .and_then(|p| p.parent().map(std::path::Path::to_path_buf))
    {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", parent.display());
    }
}
