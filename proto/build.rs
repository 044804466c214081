//! Generates the gRPC code of `proto/acrnav.proto` (messages, clients, servers) and the encoded
//! file descriptor set served by reflection. `protoc` comes from `PROTOC` or the `PATH`
//! (`scripts/setup.sh` installs it).

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/acrnav.proto");
    println!("cargo:rerun-if-env-changed=PROTOC");
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .file_descriptor_set_path(out_dir.join("acrnav_descriptor.bin"))
        .compile_protos(&["proto/acrnav.proto"], &["proto"])
        .map_err(|e| {
            format!(
                "compiling proto/acrnav.proto failed (is protoc installed? run ./scripts/setup.sh \
                 or set PROTOC): {e}"
            )
        })?;
    Ok(())
}
