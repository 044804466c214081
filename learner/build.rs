//! Adds an rpath to the libtorch libraries so that test and example binaries of this crate run
//! without LD_LIBRARY_PATH. LIBTORCH comes from `.cargo/config.toml` (laid out by scripts/setup.sh).
fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if let Ok(dir) = std::env::var("LIBTORCH") {
        let lib = std::path::Path::new(&dir)
            .join("lib")
            .join("libtorch_cpu.so");
        // The layout holds symlinks into the wheel; its own RUNPATH ($ORIGIN) resolves from the real folder.
        if let Ok(real) = std::fs::canonicalize(&lib) {
            if let Some(parent) = real.parent() {
                println!("cargo:rustc-link-arg=-Wl,-rpath,{}", parent.display());
            }
        }
    }
}
