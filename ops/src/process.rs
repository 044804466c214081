//! What every server binary's `main` does before it hands over to its library's `run`: logging
//! to stderr ([`init_logging`]), the runtime, signals and operational settings ([`serve`]), and
//! binding the main listener with the bound address announced ([`bind_announced`]: stdout and,
//! when asked, an address file written atomically, how scripts and tests learn a port-0 address
//! without parsing output).

use std::fmt::Display;
use std::path::Path;

use tokio::net::{TcpListener, ToSocketAddrs};

use crate::OpsError;

/// Structured `tracing` to stderr, filtered by `RUST_LOG` (default `info`).
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
}

/// Binds `addr` for `component` (e.g. `replay-server`), prints `<component> listening on
/// <addr>` on stdout and, with `addr_file`, writes the bound address there durably (a reader
/// sees no file or the whole address, never part of it). The errors name the address or the file.
pub async fn bind_announced<A>(
    component: &str,
    addr: A,
    addr_file: Option<&Path>,
) -> Result<TcpListener, OpsError>
where
    A: ToSocketAddrs + Display,
{
    let listener = TcpListener::bind(&addr)
        .await
        .map_err(|source| OpsError::Io {
            what: format!("{component}: cannot listen on {addr}"),
            source,
        })?;
    let bound = listener.local_addr().map_err(|source| OpsError::Io {
        what: format!("{component}: reading the address bound for {addr}"),
        source,
    })?;
    println!("{component} listening on {bound}");
    if let Some(path) = addr_file {
        acrnav_replay::fsio::write_atomic(path, bound.to_string().as_bytes()).map_err(
            |source| OpsError::Write {
                what: format!("{component}: the address file"),
                source,
            },
        )?;
    }
    Ok(listener)
}

/// The future a server's `run` gets as its shutdown: the first SIGINT or SIGTERM.
pub type Shutdown = std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send + 'static>>;

/// A server binary's life once its arguments are parsed, the same for every server: a Tokio
/// runtime (`worker_threads`, or one per core for `None`), the signal handlers registered before
/// anything else (see [`crate::shutdown_signal`]), the operational settings loaded and their
/// side listeners bound, the main listener bound and announced ([`bind_announced`]), then
/// `run(listener, ops, shutdown)`, the library's entry point that tests call in-process.
pub fn serve<A, F, Fut, E>(
    component: &str,
    worker_threads: Option<usize>,
    ops: &crate::OpsArgs,
    listen: A,
    addr_file: Option<&Path>,
    run: F,
) -> Result<(), E>
where
    A: ToSocketAddrs + Display,
    F: FnOnce(TcpListener, crate::Ops, Shutdown) -> Fut,
    Fut: std::future::Future<Output = Result<(), E>>,
    E: From<OpsError>,
{
    let mut builder = tokio::runtime::Builder::new_multi_thread();
    if let Some(n) = worker_threads {
        builder.worker_threads(n);
    }
    let rt = builder
        .enable_all()
        .build()
        .map_err(|source| OpsError::Io {
            what: format!("{component}: starting the Tokio runtime"),
            source,
        })?;
    rt.block_on(async {
        let shutdown = crate::shutdown_signal().map_err(|source| OpsError::Io {
            what: format!("{component}: installing the signal handlers"),
            source,
        })?;
        let ops = crate::Ops::bind(ops).await?;
        let listener = bind_announced(component, listen, addr_file).await?;
        run(listener, ops, Box::pin(shutdown)).await
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn the_bound_port_is_announced_in_the_address_file() {
        let dir = tempfile::tempdir().expect("temp dir");
        let file = dir.path().join("addr");
        let listener = bind_announced("test", "127.0.0.1:0", Some(&file))
            .await
            .expect("port 0 binds");
        let written = std::fs::read_to_string(&file).expect("address file");
        assert_eq!(written, listener.local_addr().expect("bound").to_string());
        assert!(
            !written.ends_with(":0"),
            "the file names the port bound, not 0"
        );
    }

    #[tokio::test]
    async fn errors_name_the_address_and_the_file() {
        let err = bind_announced("test", "127.0.0.1:99999", None)
            .await
            .expect_err("port out of range");
        assert!(err.to_string().contains("127.0.0.1:99999"), "{err}");
        let dir = tempfile::tempdir().expect("temp dir");
        let file = dir.path().join("missing-folder").join("addr");
        let err = bind_announced("test", "127.0.0.1:0", Some(&file))
            .await
            .expect_err("the folder does not exist");
        assert!(err.to_string().contains("missing-folder"), "{err}");
    }
}
