//! Fuzzing over the network: arbitrary byte strings as the gRPC message bodies of
//! `Replay/Insert`, `Replay/Sample`, `Replay/SampleStream`, `Replay/Checkpoint`, `Replay/Info`
//! and `Monitor/GetStats`, sent to a real server with a pass-through codec (the bytes go on the
//! wire as they are, in valid gRPC framing).
//!
//! Every call must end as an oracle says, computed locally by decoding the same bytes with
//! prost and validating them as the server is documented to: `INTERNAL` for an undecodable
//! body, `INVALID_ARGUMENT` naming the field for a decodable but invalid one, a reply that
//! decodes as the right message (and is consistent with the buffer) otherwise. After every case
//! the server still answers, and `buffer_size`, `inserted_total` and `rejected_batches_total`
//! moved exactly as the oracle says (for garbage: not at all).
//!
//! proptest, so it runs in the stable `cargo test` (cargo-fuzz would need a nightly toolchain
//! and is not part of the setup); ~50 cases per method, each a handful of RPCs.

use std::sync::Mutex;
use std::time::Duration;

use acrnav_proto::v1;
use acrnav_proto::v1::monitor_client::MonitorClient;
use acrnav_proto::validate::{self, MAX_ACTOR_ID_BYTES};
use acrnav_replay::Batch;
use acrnav_replay_server::{ServerConfig, client};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use prost::Message;
use prost::bytes::{Buf, BufMut};
use tokio::runtime::Runtime;
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::codegen::http::uri::PathAndQuery;
use tonic::transport::Channel;
use tonic::{Code, Request, Status};

use crate::common::*;

// ------------------------------------------------------------------ a pass-through codec

/// Sends and receives message bodies as raw bytes.
#[derive(Debug, Clone, Copy, Default)]
struct RawCodec;

#[derive(Debug)]
struct RawEncoder;

#[derive(Debug)]
struct RawDecoder;

impl Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawEncoder;
    type Decoder = RawDecoder;

    fn encoder(&mut self) -> RawEncoder {
        RawEncoder
    }

    fn decoder(&mut self) -> RawDecoder {
        RawDecoder
    }
}

impl Encoder for RawEncoder {
    type Item = Vec<u8>;
    type Error = Status;

    fn encode(&mut self, item: Vec<u8>, dst: &mut EncodeBuf<'_>) -> Result<(), Status> {
        dst.put_slice(&item);
        Ok(())
    }
}

impl Decoder for RawDecoder {
    type Item = Vec<u8>;
    type Error = Status;

    fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<Vec<u8>>, Status> {
        let mut bytes = vec![0; src.remaining()];
        src.copy_to_slice(&mut bytes);
        Ok(Some(bytes))
    }
}

type Raw = tonic::client::Grpc<Channel>;

const INSERT: &str = "/acrnav.v1.Replay/Insert";
const SAMPLE: &str = "/acrnav.v1.Replay/Sample";
const SAMPLE_STREAM: &str = "/acrnav.v1.Replay/SampleStream";
const CHECKPOINT: &str = "/acrnav.v1.Replay/Checkpoint";
const INFO: &str = "/acrnav.v1.Replay/Info";
const GET_STATS: &str = "/acrnav.v1.Monitor/GetStats";

async fn raw_client(server: &TestServer) -> Raw {
    let channel = client::connect_with_backoff(&server.addr.to_string(), Duration::from_secs(20))
        .await
        .unwrap();
    tonic::client::Grpc::new(channel)
        .max_decoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(acrnav_proto::MAX_MESSAGE_BYTES)
}

/// A request with a deadline, so that a server that hangs fails the case instead of the run.
fn request<T>(body: T) -> Request<T> {
    let mut r = Request::new(body);
    r.set_timeout(Duration::from_secs(20));
    r
}

async fn unary(raw: &mut Raw, path: &'static str, body: Vec<u8>) -> Result<Vec<u8>, Status> {
    raw.ready()
        .await
        .map_err(|e| Status::unavailable(e.to_string()))?;
    raw.unary(request(body), PathAndQuery::from_static(path), RawCodec)
        .await
        .map(tonic::Response::into_inner)
}

// ------------------------------------------------------------------ the server and its state

const MAX_SAMPLE: u32 = 256;
const MAX_PREFETCH: u32 = 8;
const PREFILL: u64 = 40;

struct Fixture {
    rt: Runtime,
    server: TestServer,
    /// The connection for the snapshots, made once.
    monitor: MonitorClient<AuthChannel>,
    /// The snapshot taken at the end of the last case that passed (each unary call costs a
    /// round trip of tens of milliseconds, so a case reuses it as its "before").
    last: Mutex<Option<Snapshot>>,
    _dir: tempfile::TempDir,
}

fn fixture() -> Fixture {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg: ServerConfig = config();
    cfg.max_sample_batch = MAX_SAMPLE as usize;
    cfg.max_prefetch = MAX_PREFETCH as usize;
    cfg.checkpoint.dir = Some(dir.path().join("ckpt"));
    cfg.checkpoint.on_exit = Some(false);
    let (server, monitor) = rt.block_on(async {
        let server = TestServer::start(cfg).await;
        let mut replay = server.replay().await;
        insert_ok(&mut replay, vec![batch(0, PREFILL as usize)]).await;
        let monitor = server.monitor().await;
        (server, monitor)
    });
    Fixture {
        rt,
        server,
        monitor,
        last: Mutex::new(None),
        _dir: dir,
    }
}

/// What the oracle checks before and after each case (from `GetStats`, which also shows the
/// server is still up).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Snapshot {
    /// `buffer_size`.
    size: u64,
    /// `inserted_total`.
    total_inserted: u64,
    /// `rejected_batches_total`.
    rejected: f64,
}

impl Fixture {
    /// The state before a case: the last passing case's final snapshot, or a new one.
    async fn before(&self) -> Snapshot {
        let last = self.last.lock().unwrap().take();
        match last {
            Some(s) => s,
            None => snapshot(self).await,
        }
    }

    /// A case passed with the server in state `s`.
    fn passed(&self, s: Snapshot) -> Result<(), TestCaseError> {
        *self.last.lock().unwrap() = Some(s);
        Ok(())
    }
}

async fn snapshot(f: &Fixture) -> Snapshot {
    let stats = f
        .monitor
        .clone()
        .get_stats(v1::StatsRequest {})
        .await
        .unwrap()
        .into_inner();
    Snapshot {
        size: gauge(&stats, "buffer_size") as u64,
        total_inserted: counter(&stats, "inserted_total") as u64,
        rejected: counter(&stats, "rejected_batches_total"),
    }
}

fn expect_status(got: &Status, code: Code, mentions: &str) -> Result<(), TestCaseError> {
    prop_assert_eq!(got.code(), code, "status {:?}", got);
    prop_assert!(
        got.message().contains(mentions),
        "status message `{}` does not mention `{}`",
        got.message(),
        mentions
    );
    Ok(())
}

/// A reply body that must be a valid sampled batch of `n` transitions of the server's dims.
fn check_sampled_body(body: &[u8], n: u32, total: u64) -> Result<(), TestCaseError> {
    let s = v1::SampledBatch::decode(body);
    prop_assert!(s.is_ok(), "reply does not decode as SampledBatch");
    let s = s.unwrap();
    prop_assert_eq!((s.obs_dim, s.act_dim, s.count), (OD as u32, AD as u32, n));
    prop_assert_eq!(s.total_inserted, total);
    let flags_ok = s
        .terminated
        .iter()
        .chain(&s.truncated)
        .all(|&f| f == 0.0 || f == 1.0);
    let b = Batch::try_from(s);
    prop_assert!(b.is_ok(), "sampled batch has a bad shape: {:?}", b.err());
    let b = b.unwrap();
    prop_assert!(flags_ok);
    prop_assert!(
        b.obs
            .iter()
            .chain(&b.actions)
            .chain(&b.rewards)
            .chain(&b.next_obs)
            .all(|x| x.is_finite())
    );
    Ok(())
}

// ------------------------------------------------------------------ inputs

#[derive(Debug, Clone)]
enum ByteOp {
    Flip(prop::sample::Index, u8),
    Truncate(prop::sample::Index),
    Insert(prop::sample::Index, Vec<u8>),
    Duplicate(prop::sample::Index, prop::sample::Index),
}

fn byte_op() -> impl Strategy<Value = ByteOp> {
    prop_oneof![
        3 => (any::<prop::sample::Index>(), 1u8..=255).prop_map(|(i, x)| ByteOp::Flip(i, x)),
        1 => any::<prop::sample::Index>().prop_map(ByteOp::Truncate),
        1 => (any::<prop::sample::Index>(), prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(i, b)| ByteOp::Insert(i, b)),
        1 => (any::<prop::sample::Index>(), any::<prop::sample::Index>())
            .prop_map(|(a, b)| ByteOp::Duplicate(a, b)),
    ]
}

fn mutate(mut bytes: Vec<u8>, ops: &[ByteOp]) -> Vec<u8> {
    for op in ops {
        match op {
            ByteOp::Flip(at, x) if !bytes.is_empty() => {
                let i = at.index(bytes.len());
                bytes[i] ^= x;
            }
            ByteOp::Truncate(at) => bytes.truncate(at.index(bytes.len() + 1)),
            ByteOp::Insert(at, b) => {
                let i = at.index(bytes.len() + 1);
                bytes.splice(i..i, b.iter().copied());
            }
            ByteOp::Duplicate(a, b) if !bytes.is_empty() => {
                let (x, y) = (a.index(bytes.len()), b.index(bytes.len()));
                let (lo, hi) = (x.min(y), x.max(y));
                let part = bytes[lo..=hi].to_vec();
                bytes.extend(part);
            }
            _ => {}
        }
    }
    bytes
}

/// Noise, or one of `seeds` (encodings of valid and invalid requests) with a few byte-level
/// mutations (flips, cuts, insertions, duplicated ranges).
fn body(seeds: Vec<Vec<u8>>) -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        1 => prop::collection::vec(any::<u8>(), 0..96),
        3 => (prop::sample::select(seeds), prop::collection::vec(byte_op(), 0..4))
            .prop_map(|(seed, ops)| mutate(seed, &ops)),
    ]
}

fn insert_seeds() -> Vec<Vec<u8>> {
    let mut wrong_dim = batch(3000, 2);
    wrong_dim.obs_dim = 4;
    let mut nan = batch(3000, 2);
    nan.rewards[1] = f32::NAN;
    let mut long_id = batch(3000, 1);
    long_id.actor_id = "a".repeat(MAX_ACTOR_ID_BYTES + 1);
    vec![
        batch(1000, 3).encode_to_vec(),
        batch(2000, 1).encode_to_vec(),
        wrong_dim.encode_to_vec(),
        nan.encode_to_vec(),
        long_id.encode_to_vec(),
        Vec::new(),
    ]
}

fn request_seeds<M: Message>(requests: &[M]) -> Vec<Vec<u8>> {
    requests.iter().map(Message::encode_to_vec).collect()
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        // Inputs are cheap to make; failing cases shrink against a live server.
        max_shrink_iters: 256,
        ..Config::default()
    })
}

// ------------------------------------------------------------------ per method

/// Insert: a stream of 1 to 4 arbitrary bodies. Each body in turn, until one fails: an
/// undecodable one ends the stream with INTERNAL; a decodable invalid one with
/// INVALID_ARGUMENT naming the validator's field (counted as rejected); a valid one is stored
/// and acknowledged.
#[test]
fn fuzz_insert() {
    let f = fixture();
    let strategy = prop::collection::vec(body(insert_seeds()), 1..=4);
    let raw = f.rt.block_on(raw_client(&f.server));
    runner(50)
        .run(&strategy, |bodies| {
            let mut raw = raw.clone();
            f.rt.block_on(async {
                let before = f.before().await;
                // The oracle: acks expected, then the final status, and what it changes.
                let mut want_acks = Vec::new();
                let mut want_end: Option<(Code, String)> = None;
                let mut rejected = 0.0;
                for b in &bodies {
                    match v1::TransitionBatch::decode(&b[..]) {
                        Err(_) => {
                            want_end = Some((Code::Internal, "decode".into()));
                            break;
                        }
                        Ok(batch) => match validate::transitions_ref(&batch, OD, AD, 65_536) {
                            Ok(t) => want_acks.push((batch.seq, t.len() as u32)),
                            Err(e) => {
                                want_end = Some((Code::InvalidArgument, e.field().to_owned()));
                                rejected = 1.0;
                                break;
                            }
                        },
                    }
                }
                raw.ready().await.unwrap();
                let call = raw
                    .streaming(
                        request(tokio_stream::iter(bodies.clone())),
                        PathAndQuery::from_static(INSERT),
                        RawCodec,
                    )
                    .await;
                let mut acks = Vec::new();
                let end = match call {
                    Err(status) => Some(status),
                    Ok(response) => {
                        let mut stream = response.into_inner();
                        loop {
                            match stream.message().await {
                                Ok(Some(ack)) => acks.push(ack),
                                Ok(None) => break None,
                                Err(status) => break Some(status),
                            }
                        }
                    }
                };
                let acks: Vec<(u64, u32)> = acks
                    .iter()
                    .map(|a| {
                        let ack = v1::InsertAck::decode(&a[..]).expect("an ack decodes");
                        (ack.seq, ack.accepted)
                    })
                    .collect();
                prop_assert_eq!(&acks, &want_acks);
                match (&end, &want_end) {
                    (None, None) => {}
                    (Some(status), Some((code, field))) => expect_status(status, *code, field)?,
                    _ => {
                        return Err(TestCaseError::fail(format!(
                            "stream ended with {end:?}, expected {want_end:?}"
                        )));
                    }
                }
                let inserted: u64 = want_acks.iter().map(|&(_, n)| u64::from(n)).sum();
                let after = snapshot(&f).await;
                prop_assert_eq!(after.total_inserted, before.total_inserted + inserted);
                prop_assert_eq!(after.size, (before.size + inserted).min(1000));
                prop_assert_eq!(after.rejected, before.rejected + rejected);
                f.passed(after)
            })
        })
        .unwrap();
    f.rt.block_on(f.server.stop()).unwrap();
}

/// Sample: INTERNAL for garbage, INVALID_ARGUMENT naming `batch_size` outside 1..=max, else a
/// valid batch of that size; the buffer is unchanged either way.
#[test]
fn fuzz_sample() {
    let f = fixture();
    let seeds = request_seeds(&[
        v1::SampleRequest { batch_size: 1 },
        v1::SampleRequest {
            batch_size: MAX_SAMPLE,
        },
        v1::SampleRequest {
            batch_size: MAX_SAMPLE + 1,
        },
        v1::SampleRequest { batch_size: 0 },
        v1::SampleRequest {
            batch_size: u32::MAX,
        },
    ]);
    let raw = f.rt.block_on(raw_client(&f.server));
    runner(50)
        .run(&body(seeds), |bytes| {
            let mut raw = raw.clone();
            f.rt.block_on(async {
                let before = f.before().await;
                let got = unary(&mut raw, SAMPLE, bytes.clone()).await;
                match (v1::SampleRequest::decode(&bytes[..]), got) {
                    (Err(_), Err(status)) => expect_status(&status, Code::Internal, "decode")?,
                    (Ok(r), Err(status)) if r.batch_size == 0 || r.batch_size > MAX_SAMPLE => {
                        expect_status(&status, Code::InvalidArgument, "batch_size")?;
                    }
                    (Ok(r), Ok(reply)) if (1..=MAX_SAMPLE).contains(&r.batch_size) => {
                        check_sampled_body(&reply, r.batch_size, before.total_inserted)?;
                    }
                    (decoded, got) => {
                        return Err(TestCaseError::fail(format!(
                            "request {decoded:?} got {:?}",
                            got.map(|b| b.len())
                        )));
                    }
                }
                let after = snapshot(&f).await;
                prop_assert_eq!(after, before);
                f.passed(after)
            })
        })
        .unwrap();
    f.rt.block_on(f.server.stop()).unwrap();
}

/// SampleStream: INTERNAL for garbage, INVALID_ARGUMENT naming `batch_size` or `prefetch`,
/// else valid batches (up to 3 are read; `max_batches` 1..=3 ends the stream there).
#[test]
fn fuzz_sample_stream() {
    let f = fixture();
    let seeds = request_seeds(&[
        v1::SampleStreamRequest {
            batch_size: 8,
            prefetch: 2,
            max_batches: 3,
        },
        v1::SampleStreamRequest {
            batch_size: 1,
            prefetch: 0,
            max_batches: 0,
        },
        v1::SampleStreamRequest {
            batch_size: 4,
            prefetch: MAX_PREFETCH + 1,
            max_batches: 1,
        },
        v1::SampleStreamRequest {
            batch_size: 0,
            prefetch: 1,
            max_batches: u64::MAX,
        },
    ]);
    let raw = f.rt.block_on(raw_client(&f.server));
    runner(50)
        .run(&body(seeds), |bytes| {
            let mut raw = raw.clone();
            f.rt.block_on(async {
                let before = f.before().await;
                raw.ready().await.unwrap();
                let call = raw
                    .server_streaming(
                        request(bytes.clone()),
                        PathAndQuery::from_static(SAMPLE_STREAM),
                        RawCodec,
                    )
                    .await;
                // The first outcome: an error status (at the call or as the first message), or
                // up to 3 batches and how the stream went on.
                let mut batches = Vec::new();
                let mut end = None;
                match call {
                    Err(status) => end = Some(Err(status)),
                    Ok(response) => {
                        let mut stream = response.into_inner();
                        while batches.len() < 3 {
                            match stream.message().await {
                                Ok(Some(b)) => batches.push(b),
                                Ok(None) => {
                                    end = Some(Ok(()));
                                    break;
                                }
                                Err(status) => {
                                    end = Some(Err(status));
                                    break;
                                }
                            }
                        }
                        if end.is_none() && batches.len() == 3 {
                            // A stream of exactly 3 must end now; a longer one is dropped.
                            if let Ok(r) = v1::SampleStreamRequest::decode(&bytes[..])
                                && r.max_batches == 3
                            {
                                let next = stream.message().await;
                                prop_assert!(
                                    matches!(next, Ok(None)),
                                    "{:?}",
                                    next.map(|b| b.map(|b| b.len()))
                                );
                                end = Some(Ok(()));
                            }
                        }
                    }
                }
                match v1::SampleStreamRequest::decode(&bytes[..]) {
                    Err(_) => {
                        prop_assert!(batches.is_empty());
                        match &end {
                            Some(Err(status)) => expect_status(status, Code::Internal, "decode")?,
                            other => {
                                return Err(TestCaseError::fail(format!("garbage got {other:?}")));
                            }
                        }
                    }
                    Ok(r)
                        if r.batch_size == 0
                            || r.batch_size > MAX_SAMPLE
                            || r.prefetch > MAX_PREFETCH =>
                    {
                        prop_assert!(batches.is_empty());
                        let field = if r.batch_size == 0 || r.batch_size > MAX_SAMPLE {
                            "batch_size"
                        } else {
                            "prefetch"
                        };
                        match &end {
                            Some(Err(status)) => {
                                expect_status(status, Code::InvalidArgument, field)?
                            }
                            other => {
                                return Err(TestCaseError::fail(format!("{r:?} got {other:?}")));
                            }
                        }
                    }
                    Ok(r) => {
                        let want = if r.max_batches == 0 {
                            3
                        } else {
                            r.max_batches.min(3)
                        } as usize;
                        prop_assert_eq!(batches.len(), want, "{:?} ended with {:?}", r, end);
                        for b in &batches {
                            check_sampled_body(b, r.batch_size, before.total_inserted)?;
                        }
                        if (1..=3).contains(&r.max_batches) {
                            prop_assert!(matches!(end, Some(Ok(()))), "{:?}", end);
                        } else {
                            prop_assert!(end.is_none(), "{:?}", end);
                        }
                    }
                }
                let after = snapshot(&f).await;
                prop_assert_eq!(after, before);
                f.passed(after)
            })
        })
        .unwrap();
    f.rt.block_on(f.server.stop()).unwrap();
}

/// Checkpoint, Info and GetStats take empty requests: anything that decodes (unknown fields
/// are skipped) gets a valid reply consistent with the buffer, anything else INTERNAL.
#[test]
fn fuzz_checkpoint_info_and_stats() {
    let f = fixture();
    let strategy = (
        0usize..3,
        body(vec![Vec::new(), vec![0x08, 0x01], vec![0x0a, 0x00]]),
    );
    let raw = f.rt.block_on(raw_client(&f.server));
    runner(60)
        .run(&strategy, |(method, bytes)| {
            let mut raw = raw.clone();
            f.rt.block_on(async {
                let before = f.before().await;
                let path = [CHECKPOINT, INFO, GET_STATS][method];
                let got = unary(&mut raw, path, bytes.clone()).await;
                // All three requests are empty messages: they decode alike.
                let decodes = v1::CheckpointRequest::decode(&bytes[..]).is_ok();
                prop_assert_eq!(decodes, v1::StatsRequest::decode(&bytes[..]).is_ok());
                match (decodes, got) {
                    (false, Err(status)) => expect_status(&status, Code::Internal, "decode")?,
                    (true, Ok(reply)) => match method {
                        0 => {
                            let r = v1::CheckpointReply::decode(&reply[..]);
                            prop_assert!(r.is_ok());
                            prop_assert_eq!(r.unwrap().transitions, before.size);
                        }
                        1 => {
                            let r = v1::ReplayInfo::decode(&reply[..]);
                            prop_assert!(r.is_ok());
                            let r = r.unwrap();
                            prop_assert_eq!(
                                (r.size, r.total_inserted),
                                (before.size, before.total_inserted)
                            );
                        }
                        _ => {
                            let r = v1::Stats::decode(&reply[..]);
                            prop_assert!(r.is_ok());
                            let r = r.unwrap();
                            prop_assert_eq!(r.component.as_str(), "replay-server");
                            prop_assert_eq!(
                                counter(&r, "inserted_total"),
                                before.total_inserted as f64
                            );
                        }
                    },
                    (decodes, got) => {
                        return Err(TestCaseError::fail(format!(
                            "{path}: decodes {decodes}, got {:?}",
                            got.map(|b| b.len())
                        )));
                    }
                }
                let after = snapshot(&f).await;
                prop_assert_eq!(after, before);
                f.passed(after)
            })
        })
        .unwrap();
    f.rt.block_on(f.server.stop()).unwrap();
}

/// A body above the limit is refused before decoding (5 MiB to `Monitor`, whose limit is
/// tonic's default 4 MiB), a large garbage body within the limit (`Replay`: 64 MiB) is
/// INTERNAL; the server stays up and unchanged.
#[test]
fn oversized_and_large_garbage_bodies() {
    let f = fixture();
    f.rt.block_on(async {
        let before = snapshot(&f).await;
        let mut raw = raw_client(&f.server).await;
        let big = vec![0xffu8; 5 << 20];
        let status = unary(&mut raw, GET_STATS, big.clone()).await.unwrap_err();
        assert!(
            matches!(status.code(), Code::OutOfRange | Code::ResourceExhausted),
            "{status:?}"
        );
        let status = unary(&mut raw, SAMPLE, big).await.unwrap_err();
        assert_eq!(status.code(), Code::Internal, "{status:?}");
        assert_eq!(snapshot(&f).await, before);
    });
    f.rt.block_on(f.server.stop()).unwrap();
}

/// `actor_id` is bounded (the server keeps every id it accepted in its monitoring): a longer
/// one is INVALID_ARGUMENT naming `actor_id`; and however many distinct ids clients make up,
/// the monitoring keeps at most 4096 actors.
#[test]
fn actor_ids_are_bounded() {
    let f = fixture();
    f.rt.block_on(async {
        let mut replay = f.server.replay().await;
        let mut b = batch(500, 1);
        b.actor_id = "x".repeat(MAX_ACTOR_ID_BYTES + 1);
        let (acks, status) = insert(&mut replay, vec![b]).await;
        assert!(acks.is_empty());
        let status = status.expect("a too long actor_id is refused");
        assert_eq!(status.code(), Code::InvalidArgument);
        assert!(status.message().contains("actor_id"), "{status:?}");
        let mut b = batch(500, 1);
        b.actor_id = "y".repeat(MAX_ACTOR_ID_BYTES);
        insert_ok(&mut replay, vec![b]).await;

        let batches: Vec<v1::TransitionBatch> = (0..4200)
            .map(|i| {
                let mut b = batch(600, 1);
                b.actor_id = format!("made-up-{i}");
                b.episodes.clear();
                b
            })
            .collect();
        insert_ok(&mut replay, batches).await;
        let stats = f.server.stats().await;
        assert_eq!(
            counter(&stats, "inserted_total"),
            (PREFILL + 1 + 4200) as f64
        );
        assert!(
            gauge(&stats, "actors") <= 4096.0,
            "{}",
            gauge(&stats, "actors")
        );
        assert_eq!(stats.actors.len() as f64, gauge(&stats, "actors"));
        // The newest ids are the ones kept.
        assert!(stats.actors.iter().any(|a| a.actor_id == "made-up-4199"));
    });
    f.rt.block_on(f.server.stop()).unwrap();
}
