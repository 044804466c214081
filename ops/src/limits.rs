//! Limits per server and per client, so that one client cannot exhaust a server's memory or
//! crowd out the others.
//!
//! - Connections: [`incoming`] hands the server at most [`ConnectionLimits::total`] open
//!   connections, and at most [`ConnectionLimits::per_ip`] from one peer address. A connection
//!   over either limit is closed on accept and counted ([`ConnectionTable::refused`]); its
//!   client sees a reset and reconnects with backoff ([`crate::client`]), so an honest client
//!   from another address is still served while one address floods.
//! - The Prometheus endpoint ([`crate::metrics::serve`]) takes the same slots from a table of
//!   its own with the smaller [`METRICS_CONNECTIONS`].
//! - Streams: every server built by [`crate::Security::server`] allows at most
//!   [`MAX_CONCURRENT_STREAMS`] concurrent HTTP/2 streams per connection (more wait on the
//!   client side instead of holding server memory).
//!
//! Invariant of [`ConnectionTable`]: a slot is taken before a connection reaches the server and
//! given back when the server drops the connection ([`Slot`]'s `Drop`), so the counts equal the
//! open connections at all times and never drift.
//!
//! # Layout
//! - [`ConnectionLimits`], [`ConnectionTable`], [`Slot`]: the limits and the pure count.
//! - [`incoming`], [`incoming_with`]: the accepted-connection stream every server serves from.
//! - [`MAX_TRACKED_ACTORS`], [`make_room`]: the cap on per-actor tables (replay-server, learner).

use std::collections::HashMap;
use std::net::IpAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::task::{Context, Poll};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tonic::codegen::tokio_stream::Stream;
use tonic::transport::server::{Connected, TcpConnectInfo, TcpIncoming};
use tracing::debug;

/// Open connections one server holds at most.
pub const MAX_CONNECTIONS: usize = 512;
/// Open connections from one peer address at most (an actor holds 2-3; a host running
/// `acrnav run` with 16 actors about 50).
pub const MAX_CONNECTIONS_PER_IP: usize = 128;
/// Open connections the Prometheus endpoint (`--metrics-listen`) holds at most, and from one
/// peer address (a scraper keeps one per target; `curl` by hand opens one at a time).
pub const METRICS_CONNECTIONS: ConnectionLimits = ConnectionLimits {
    total: 64,
    per_ip: 16,
};
/// Concurrent HTTP/2 streams per connection at most (an actor uses 3: insert, watch, report).
pub const MAX_CONCURRENT_STREAMS: u32 = 64;

/// Actors one server keeps per-actor statistics for at most; past it the one seen longest ago
/// is forgotten ([`make_room`]), so made-up actor ids cannot grow a server's memory.
pub const MAX_TRACKED_ACTORS: usize = 4096;

/// Makes room for `key` in a table capped at `cap` entries: when the table is full and `key` is
/// new, removes the entry with the oldest `seen`. Afterwards inserting `key` keeps the table
/// within `cap`.
pub fn make_room<K, V, T>(table: &mut HashMap<K, V>, cap: usize, key: &K, seen: impl Fn(&V) -> T)
where
    K: std::hash::Hash + Eq + Clone,
    T: Ord,
{
    if table.len() < cap || table.contains_key(key) {
        return;
    }
    if let Some(stalest) = table
        .iter()
        .min_by_key(|(_, v)| seen(v))
        .map(|(k, _)| k.clone())
    {
        table.remove(&stalest);
    }
}

/// How many connections a server admits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionLimits {
    /// Open connections in all.
    pub total: usize,
    /// Open connections from one peer address.
    pub per_ip: usize,
}

impl Default for ConnectionLimits {
    fn default() -> Self {
        Self {
            total: MAX_CONNECTIONS,
            per_ip: MAX_CONNECTIONS_PER_IP,
        }
    }
}

#[derive(Debug, Default)]
struct Counts {
    total: usize,
    per_ip: HashMap<IpAddr, usize>,
}

/// The open connections of one server, by peer address (see the module's invariant).
#[derive(Debug)]
pub struct ConnectionTable {
    limits: ConnectionLimits,
    counts: Mutex<Counts>,
    refused: AtomicU64,
}

/// One admitted connection's place in its [`ConnectionTable`], given back on drop.
#[derive(Debug)]
pub struct Slot {
    table: Arc<ConnectionTable>,
    ip: IpAddr,
}

impl ConnectionTable {
    /// An empty table with these limits.
    pub fn new(limits: ConnectionLimits) -> Arc<Self> {
        Arc::new(Self {
            limits,
            counts: Mutex::default(),
            refused: AtomicU64::new(0),
        })
    }

    /// A slot for a connection from `ip`, or `None` (counted) when a limit is reached.
    pub fn admit(self: &Arc<Self>, ip: IpAddr) -> Option<Slot> {
        let mut c = self.counts.lock().unwrap_or_else(PoisonError::into_inner);
        let from_ip = c.per_ip.get(&ip).copied().unwrap_or(0);
        if c.total >= self.limits.total || from_ip >= self.limits.per_ip {
            self.refused.fetch_add(1, Ordering::Relaxed);
            return None;
        }
        c.total += 1;
        *c.per_ip.entry(ip).or_insert(0) += 1;
        Some(Slot {
            table: Arc::clone(self),
            ip,
        })
    }

    /// Open connections now.
    pub fn open(&self) -> usize {
        self.counts
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .total
    }

    /// Connections closed on accept for a limit, so far.
    pub fn refused(&self) -> u64 {
        self.refused.load(Ordering::Relaxed)
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut c = self
            .table
            .counts
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        debug_assert!(c.total > 0, "a slot outlived its count");
        c.total = c.total.saturating_sub(1);
        if let Some(n) = c.per_ip.get_mut(&self.ip) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                c.per_ip.remove(&self.ip);
            }
        }
    }
}

/// An accepted connection holding its [`Slot`].
#[derive(Debug)]
pub struct LimitedStream {
    inner: TcpStream,
    _slot: Slot,
}

impl Connected for LimitedStream {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.inner.connect_info()
    }
}

impl AsyncRead for LimitedStream {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for LimitedStream {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.get_mut().inner).poll_write(cx, buf)
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.get_mut().inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

/// The accepted connections of a listener, within a [`ConnectionTable`]'s limits.
#[derive(Debug)]
pub struct LimitedIncoming {
    inner: Pin<Box<TcpIncoming>>,
    table: Arc<ConnectionTable>,
}

impl Stream for LimitedIncoming {
    type Item = std::io::Result<LimitedStream>;

    fn poll_next(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        let this = self.get_mut();
        loop {
            let stream = match this.inner.as_mut().poll_next(cx) {
                Poll::Ready(Some(Ok(s))) => s,
                Poll::Ready(Some(Err(e))) => return Poll::Ready(Some(Err(e))),
                Poll::Ready(None) => return Poll::Ready(None),
                Poll::Pending => return Poll::Pending,
            };
            // A peer gone before we look is a connection not worth a slot.
            let Ok(peer) = stream.peer_addr() else {
                continue;
            };
            match this.table.admit(peer.ip()) {
                Some(slot) => {
                    return Poll::Ready(Some(Ok(LimitedStream {
                        inner: stream,
                        _slot: slot,
                    })));
                }
                None => debug!(%peer, "connection closed on accept: connection limit reached"),
            }
        }
    }
}

/// The accepted connections of `listener` with `TCP_NODELAY` set (tonic's builder option does
/// not reach sockets of an incoming stream made by hand, and without it a small reply waits
/// ~40 ms for the peer's delayed ACK), within the default [`ConnectionLimits`].
pub fn incoming(listener: TcpListener) -> LimitedIncoming {
    incoming_with(listener, ConnectionLimits::default()).0
}

/// [`incoming`] with these limits, and the table that counts them (for tests and stats).
pub fn incoming_with(
    listener: TcpListener,
    limits: ConnectionLimits,
) -> (LimitedIncoming, Arc<ConnectionTable>) {
    let table = ConnectionTable::new(limits);
    let inner = Box::pin(TcpIncoming::from(listener).with_nodelay(Some(true)));
    (
        LimitedIncoming {
            inner,
            table: Arc::clone(&table),
        },
        table,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_are_counted_per_address_and_given_back() {
        let t = ConnectionTable::new(ConnectionLimits {
            total: 3,
            per_ip: 2,
        });
        let (a, b): (IpAddr, IpAddr) = ("10.0.0.1".parse().unwrap(), "10.0.0.2".parse().unwrap());
        let a1 = t.admit(a).expect("first from a");
        let a2 = t.admit(a).expect("second from a");
        assert!(t.admit(a).is_none(), "a third from a is over per_ip");
        let b1 = t.admit(b).expect("b is served while a floods");
        assert!(t.admit(b).is_none(), "over total");
        assert_eq!((t.open(), t.refused()), (3, 2));
        drop(a1);
        let b2 = t.admit(b).expect("a slot given back is reused");
        drop((a2, b1, b2));
        assert_eq!(t.open(), 0);
        assert!(t.counts.lock().unwrap().per_ip.is_empty());
    }

    #[test]
    fn make_room_forgets_the_stalest_only_when_full_and_new() {
        let mut m: HashMap<&str, u32> = [("a", 5), ("b", 1), ("c", 9)].into_iter().collect();
        make_room(&mut m, 3, &"a", |v| *v);
        assert_eq!(m.len(), 3, "a known key needs no room");
        make_room(&mut m, 3, &"d", |v| *v);
        assert!(!m.contains_key("b") && m.len() == 2, "{m:?}");
        make_room(&mut m, 3, &"e", |v| *v);
        assert_eq!(m.len(), 2, "not full: nothing forgotten");
    }
}
