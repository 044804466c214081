//! Adds an rpath to the libtorch libraries so that test and example binaries of this crate run
//! without LD_LIBRARY_PATH. LIBTORCH comes from `.cargo/config.toml` (laid out by scripts/setup.sh).
fn main() {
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
