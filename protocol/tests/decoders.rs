//! Fuzzing every decoder a peer can reach, with proptest (cargo-fuzz needs a nightly toolchain
//! that CI does not have): random bytes, and valid messages with bytes flipped, cut or
//! inserted. Each decoder must return a value or an error, never panic. The corpus is
//! `tests/corpus/`: hand-made hostile inputs (wrong versions, NaN and overflowing numbers, deep
//! nesting, oversized length prefixes) that are both checked on their own and mutated. Add a file
//! there for every input that ever broke a decoder; proptest also records the failing seeds it
//! finds in `proptest-regressions/`.

use proptest::prelude::*;

use prehend_protocol::codec::{from_json, from_postcard, to_json, to_postcard};
use prehend_protocol::experiment::{ExperimentSpec, builtin, builtin_names};
use prehend_protocol::fit::Dataset;
use prehend_protocol::kinds::adaptation::{AdaptEpisodeOutcome, AdaptQuery, StoredMixture};
use prehend_protocol::kinds::haptic::PolicyQuery;
use prehend_protocol::trial::{SmokeOutcome, TrialOutcome, TrialSpec};
use prehend_protocol::work::{
    ItemResult, ItemStatus, LeaseReply, LeaseRequest, ModelBlob, ModelRef, ModelRequest, Report,
    ReportAck, WorkItem,
};

/// Every postcard decoder of the worker path and of stored records.
fn decode_postcard(bytes: &[u8]) {
    let _ = from_postcard::<LeaseRequest>(bytes);
    let _ = from_postcard::<LeaseReply>(bytes);
    let _ = from_postcard::<Report>(bytes);
    let _ = from_postcard::<ReportAck>(bytes);
    let _ = from_postcard::<ModelRequest>(bytes);
    let _ = from_postcard::<ModelBlob>(bytes);
    let _ = from_postcard::<WorkItem>(bytes);
    let _ = from_postcard::<TrialSpec>(bytes);
    let _ = from_postcard::<TrialOutcome>(bytes);
    let _ = from_postcard::<ExperimentSpec>(bytes);
    let _ = from_postcard::<Dataset>(bytes);
    let _ = from_postcard::<StoredMixture>(bytes);
    let _ = from_postcard::<AdaptEpisodeOutcome>(bytes);
}

/// Every public JSON decoder, and the spec parsers (JSON and TOML).
fn decode_text(bytes: &[u8]) {
    let _ = from_json::<LeaseRequest>(bytes);
    let _ = from_json::<AdaptQuery>(bytes);
    let _ = from_json::<PolicyQuery>(bytes);
    let _ = ExperimentSpec::from_json(bytes);
    if let Ok(text) = std::str::from_utf8(bytes) {
        let _ = ExperimentSpec::from_toml(text);
    }
}

/// The committed corpus, by file name.
fn corpus() -> Vec<(String, Vec<u8>)> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/corpus");
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("tests/corpus")
        .map(|e| {
            let path = e.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&path).unwrap())
        })
        .collect();
    files.sort();
    assert!(files.len() >= 15, "the corpus went missing: {dir}");
    files
}

/// Valid messages, and the corpus, to mutate.
fn seeds() -> Vec<Vec<u8>> {
    let smoke = TrialOutcome::Smoke(SmokeOutcome {
        shape: "box".into(),
        rest_position: [0.0, 0.1, 0.02],
        rest_rotation: [0.0, 0.0, 0.0, 1.0],
        settle_time_s: 1.5,
        contacts: 4,
        settled: true,
    });
    let mut out = vec![
        to_postcard(&LeaseRequest {
            worker: "w".into(),
            max: 8,
        }),
        to_postcard(&Report {
            worker: "w".into(),
            lease: 7,
            results: vec![ItemResult {
                exp: "smoke-1".into(),
                item: 3,
                attempt: 1,
                result: ItemStatus::Done(smoke.clone()),
            }],
        }),
        to_postcard(&ModelRequest {
            exp: "fit-demo-1".into(),
            model: ModelRef {
                name: "dataset".into(),
                version: 0,
            },
        }),
        to_postcard(&Dataset {
            dim: 2,
            values: vec![0.5, 1.0, 2.0, -1.0],
        }),
        to_postcard(&smoke),
        to_json(&LeaseRequest {
            worker: "w".into(),
            max: 8,
        }),
    ];
    for name in builtin_names() {
        let spec = builtin(name).unwrap();
        out.push(to_postcard(&spec));
        out.push(serde_json::to_vec(&spec.to_value()).unwrap());
    }
    out.push(b"name = \"a\"\nkind = \"adaptation\"\n[adaptation]\nrounds = 2\n".to_vec());
    out.extend(corpus().into_iter().map(|(_, bytes)| bytes));
    out
}

#[derive(Debug, Clone)]
enum Edit {
    Flip(usize, u8),
    Cut(usize),
    Insert(usize, u8),
}

fn mutate(mut bytes: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let n = bytes.len().max(1);
        match *e {
            Edit::Flip(i, b) if !bytes.is_empty() => bytes[i % n] ^= b,
            Edit::Cut(i) => bytes.truncate(i % (n + 1)),
            Edit::Insert(i, b) => bytes.insert(i % (bytes.len() + 1), b),
            _ => {}
        }
    }
    bytes
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), 1..=255u8).prop_map(|(i, b)| Edit::Flip(i, b)),
        any::<usize>().prop_map(Edit::Cut),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_postcard(&bytes);
        decode_text(&bytes);
    }

    #[test]
    fn mutated_messages_never_panic(
        seed in any::<proptest::sample::Index>(),
        edits in proptest::collection::vec(edit(), 1..6),
    ) {
        let seeds = seeds();
        let bytes = mutate(seeds[seed.index(seeds.len())].clone(), &edits);
        decode_postcard(&bytes);
        decode_text(&bytes);
    }
}

/// The mutations reach deep: some mutated seeds still decode (the fuzzing is not all rejected at
/// the first byte).
#[test]
fn the_seeds_decode() {
    let seeds = seeds();
    assert!(from_postcard::<Report>(&seeds[1]).is_ok());
    assert!(from_postcard::<ExperimentSpec>(&seeds[6]).is_ok());
}

/// Every hostile spec in the corpus is rejected with a short error, the `ok-` ones are accepted,
/// and nothing panics on any file.
#[test]
fn the_corpus_is_rejected_cleanly() {
    for (name, bytes) in corpus() {
        decode_postcard(&bytes);
        decode_text(&bytes);
        let text = String::from_utf8_lossy(&bytes);
        let spec = if name.ends_with(".toml") {
            Some(ExperimentSpec::from_toml(&text).map(|_| ()))
        } else if name.ends_with(".json") && !name.starts_with("lease-") {
            Some(ExperimentSpec::from_json(&bytes).map(|_| ()))
        } else {
            None
        };
        if name.starts_with("ok-") {
            spec.expect(&name).expect(&name);
        } else if let Some(result) = spec {
            let err = result.expect_err(&name).to_string();
            assert!(err.len() < 1000, "{name}: the error quotes too much: {err}");
            if name.starts_with("wrong-version") || name.starts_with("negative-version") {
                assert!(err.contains("version"), "{name}: {err}");
            }
        }
    }
    let lease = |name: &str| {
        let (_, bytes) = corpus().into_iter().find(|(n, _)| n == name).unwrap();
        from_json::<LeaseRequest>(&bytes)
    };
    assert!(lease("lease-negative.json").is_err());
    assert!(from_postcard::<LeaseRequest>(b"").is_err());
}
