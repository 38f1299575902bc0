use base64::Engine;
use prehend_learn::edgel::{EdgeParams, EdgelChain, EdgelMap};
use prehend_learn::steerable::Gray;
use prehend_protocol::experiment::{ExperimentSpec, builtin};
use prehend_protocol::kinds::vision::{AspectOutcome, ChainModel};
use prehend_protocol::trial::TrialOutcome;
use rand::SeedableRng;
use serde_json::Value;

use super::*;

pub(super) fn quick() -> (ExperimentSpec, Vision) {
    let spec = builtin("vision-quick").unwrap();
    let v = Vision::new(&spec).unwrap();
    (spec, v)
}

fn planned(v: &mut Vision) -> Vec<Planned> {
    let mut out = Effects::default();
    // The aspect items (part (a)'s data items come with them: grasp_tests.rs).
    match v.plan(PlanCtx::unbounded(0, 0), &mut out).unwrap() {
        Plan::Items(items) => items.into_iter().filter(|p| p.phase == 0).collect(),
        _ => panic!("a fresh experiment plans its items"),
    }
}

fn method(errors: Vec<Option<f64>>, constellations: u32) -> MethodResult {
    MethodResult {
        errors,
        constellations,
        sampled: constellations + 3,
        refused_robust: 2,
        refused_discriminative: 1,
        refused_fit: 0,
        training_coverage: 0.95,
    }
}

/// A made-up outcome for `spec`: errors that differ by split and method.
fn outcome(spec: &TrialSpec) -> AspectOutcome {
    let TrialSpec::Aspect(a) = spec else {
        panic!("vision plans aspect items")
    };
    let n = if a.split.is_some() {
        a.test_images as usize
    } else {
        0
    };
    let s = a.split.unwrap_or(0) as f64;
    let err = |k: usize, base: f64| (base + s + (k * 7 % 13) as f64).min(180.0);
    AspectOutcome {
        filtered: method(
            (0..n)
                .map(|k| (k % 10 != 0).then(|| err(k, 10.0)))
                .collect(),
            20,
        ),
        unfiltered: method(
            (0..n)
                .map(|k| (k % 12 != 0).then(|| err(k, 14.0 + (k % 3) as f64)))
                .collect(),
            30,
        ),
        random: (0..n).map(|k| err(k, 60.0)).collect(),
        model: a.split.is_none().then(|| AspectModel {
            object: a.object,
            size: a.size,
            edge_sigma: a.learn.edge_sigma,
            edge_threshold: a.learn.edge_threshold,
            chains: vec![ChainModel {
                links: vec![[12.0, 0.3, 1.0]; a.learn.elements as usize - 1],
                threshold: 0.9,
                mu: [0.0, 0.0, 1.0],
                tau: 40.0,
                nu: 0.5,
                matched: 30,
                source: 3,
            }],
        }),
        drawings: Vec::new(),
    }
}

fn absorb_all(v: &mut Vision, items: &[Planned]) -> Effects {
    let mut out = Effects::default();
    for (i, p) in items.iter().enumerate() {
        let result = Ok(TrialOutcome::Aspect(outcome(&p.spec)));
        v.absorb(
            &Committed {
                item: i as u64,
                phase: 0,
                spec: &p.spec,
                result: &result,
            },
            &mut out,
        );
    }
    out
}

/// Per object a model item and one item per split, all on the object's one data set, every
/// split with its own seed; the outcomes validate against their specs.
#[test]
fn items_cover_every_object_and_split_on_one_data_set() {
    let (spec, mut v) = quick();
    let items = planned(&mut v);
    let t = v.table().clone();
    let grasp = t.grasp.as_ref().map_or(0, |g| g.total());
    assert_eq!(items.len() as u64 + grasp, spec.total());
    assert_eq!(items.len(), t.objects.len() * (1 + t.splits as usize));
    for (o, chunk) in items.chunks(1 + t.splits as usize).enumerate() {
        let specs: Vec<_> = chunk
            .iter()
            .map(|p| match &p.spec {
                TrialSpec::Aspect(a) => a.clone(),
                _ => panic!(),
            })
            .collect();
        assert!(specs.iter().all(|a| a.object == t.objects[o]));
        assert!(specs.iter().all(|a| a.data_seed == specs[0].data_seed));
        let splits: Vec<Option<u32>> = specs.iter().map(|a| a.split).collect();
        assert_eq!(splits, vec![None, Some(0), Some(1)]);
        let mut seeds: Vec<u64> = specs.iter().map(|a| a.seed).collect();
        seeds.dedup();
        assert_eq!(seeds.len(), specs.len());
        for (a, p) in specs.iter().zip(chunk) {
            assert_eq!(outcome(&p.spec).validate(a), Ok(()));
            a.validate().unwrap();
        }
    }
    // Two objects' data sets differ; naming one object alone keeps its data set.
    let seeds: Vec<u64> = items
        .iter()
        .map(|p| match &p.spec {
            TrialSpec::Aspect(a) => a.data_seed,
            _ => 0,
        })
        .collect();
    assert_ne!(seeds[0], seeds[3]);
}

/// Scores as computed by hand from the made-up outcomes; the model is stored as a snapshot
/// and served; a replay and a checkpoint give the same state and the same served model.
#[test]
fn scores_models_and_replay() {
    let (_, mut v) = quick();
    let items = planned(&mut v);
    let out = absorb_all(&mut v, &items);
    let names: Vec<&str> = out.snapshots.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, vec!["constellations/cup", "constellations/mug"]);
    let s = v.scores();
    // Filtered misses every 10th of 50 test images per split: 45 of 50.
    assert!((s["covered/cup/filtered"] - 0.9).abs() < 1e-12, "{s:?}");
    assert_eq!(s["covered/filtered"], 180.0);
    assert_eq!(s["tested"], 200.0);
    let mut by_hand = Vec::new();
    for split in 0..2 {
        for k in 0..50usize {
            if k % 10 != 0 {
                by_hand.push(10.0 + split as f64 + (k * 7 % 13) as f64);
            }
        }
    }
    let mean = by_hand.iter().sum::<f64>() / by_hand.len() as f64;
    assert!((s["error_mean/cup/filtered"] - mean).abs() < 1e-9);
    let (t, pairs) = v.results()[0].paired_test();
    let t = t.unwrap();
    assert!(t.mean_difference < 0.0 && t.p < 1e-6, "{t:?}");
    assert_eq!(pairs, 2 * (50 - 5 - 5 + 1));
    assert!((s["t_p/cup"] - t.p).abs() < 1e-15);
    let (version, body) = v.model("constellations").unwrap();
    assert_eq!(version, 2);
    let served: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(served["objects"]["mug"]["chains"][0]["tau"], 40.0);

    let (_, mut replayed) = quick();
    let again = planned(&mut replayed);
    absorb_all(&mut replayed, &again);
    assert_eq!(replayed.model("constellations"), v.model("constellations"));
    assert_eq!(replayed.checkpoint(), v.checkpoint());
    let (_, mut resumed) = quick();
    resumed.resume(&v.checkpoint().unwrap()).unwrap();
    assert_eq!(resumed.scores(), v.scores());
    assert_eq!(resumed.model("constellations"), v.model("constellations"));
    assert!(resumed.resume(b"\x01\x02").is_err());
    v.document().validate().unwrap();
}

/// A failed item is counted, not absorbed.
#[test]
fn a_failed_item_is_counted() {
    let (_, mut v) = quick();
    let items = planned(&mut v);
    let result = Err("crashed".to_string());
    v.absorb(
        &Committed {
            item: 1,
            phase: 0,
            spec: &items[1].spec,
            result: &result,
        },
        &mut Effects::default(),
    );
    assert_eq!(v.scores()["failed/cup"], 1.0);
}

/// An L-shaped plate on a dark ground (the learn crate's edgel test image).
fn plate(size: usize) -> Vec<f64> {
    let c = (size as f64 - 1.0) / 2.0;
    (0..size * size)
        .map(|i| {
            let (u, v) = ((i % size) as f64 - c, (i / size) as f64 - c);
            let l = (u.abs() < 18.0 && (-18.0..-6.0).contains(&v))
                || ((-18.0..-6.0).contains(&u) && v.abs() < 18.0);
            let disc = (u - 9.0).hypot(v - 9.0) < 6.0;
            if l || disc { 0.8 } else { 0.1 }
        })
        .collect()
}

/// A model of one constellation sampled from the plate, whose density is the circle at 60°
/// from z.
fn plate_model(object: AspectObject, learn: &AspectLearnParams) -> AspectModel {
    let img = Gray::new(64, 64, plate(64).iter().map(|p| *p as f32).collect()).unwrap();
    let edges = EdgeParams {
        sigma: learn.edge_sigma,
        threshold: learn.edge_threshold,
    };
    let map = EdgelMap::new(&img, &edges).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (chain, _) =
        EdgelChain::sample(&map, learn.elements as usize, (8.0, 30.0), &mut rng).unwrap();
    AspectModel {
        object,
        size: 64,
        edge_sigma: learn.edge_sigma,
        edge_threshold: learn.edge_threshold,
        chains: vec![ChainModel {
            links: chain
                .links
                .iter()
                .map(|l| [l.distance, l.direction, l.turn])
                .collect(),
            threshold: 0.9,
            mu: [0.0, 0.0, 1.0],
            tau: 50.0,
            nu: 0.5,
            matched: 10,
            source: 0,
        }],
    }
}

use prehend_protocol::kinds::vision::AspectLearnParams;
use std::sync::Arc;

fn ask(
    models: &[(AspectObject, Option<Arc<AspectModel>>)],
    learn: &AspectLearnParams,
    q: &Value,
) -> Result<Value, String> {
    serve::answer(models, learn, q.to_string().as_bytes())
        .map(|b| serde_json::from_slice(&b).unwrap())
        .map_err(|e| format!("{}: {}", e.error, e.message))
}

fn png_b64(size: u32, pixels: &[f64]) -> String {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, size, size);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        let data: Vec<u8> = pixels.iter().map(|p| (p * 255.0).round() as u8).collect();
        w.write_image_data(&data).unwrap();
    }
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

/// The policy finds the constellation in its own image, as raw pixels and as a PNG alike, and
/// answers the circle's aspects; every kind of bad query gets an error that says what is wrong.
#[test]
fn the_aspect_policy_answers_and_refuses_bad_images() {
    let learn = AspectLearnParams::default();
    let models = vec![
        (
            AspectObject::Cup,
            Some(Arc::new(plate_model(AspectObject::Cup, &learn))),
        ),
        (AspectObject::Mug, None),
    ];
    // Pixels k/255, so that the 8-bit PNG carries the same image.
    let pixels: Vec<f64> = plate(64)
        .iter()
        .map(|p| (p * 255.0).round() / 255.0)
        .collect();
    let raw = serde_json::json!({"object": "cup", "width": 64, "height": 64, "pixels": pixels});
    let a = ask(&models, &learn, &raw).unwrap();
    assert_eq!(a["covered"], true, "{a}");
    assert_eq!(a["observed"], 1);
    let first = &a["aspects"][0]["aspect"];
    let z = first[2].as_f64().unwrap();
    assert!((z - 0.5).abs() < 0.01, "{a}");
    let png = serde_json::json!({"object": "cup", "png": png_b64(64, &pixels)});
    assert_eq!(ask(&models, &learn, &png).unwrap(), a);
    // A dark image holds no edgel: not covered, no aspects.
    let blank =
        serde_json::json!({"object": "cup", "width": 64, "height": 64, "pixels": vec![0.1; 4096]});
    let b = ask(&models, &learn, &blank).unwrap();
    assert_eq!(
        (b["covered"].clone(), b["aspects"].as_array().unwrap().len()),
        (Value::Bool(false), 0)
    );

    let refused = |q: Value, says: &str| {
        let e = ask(&models, &learn, &q).unwrap_err();
        assert!(e.contains(says), "{q}: {e}");
    };
    refused(
        serde_json::json!({"object": "teapot", "png": "AA=="}),
        "no object 'teapot'",
    );
    refused(
        serde_json::json!({"object": "mug", "png": "AA=="}),
        "still being learned",
    );
    refused(
        serde_json::json!({"object": "cup", "png": "%%%"}),
        "not base64",
    );
    refused(
        serde_json::json!({"object": "cup", "png": "aGVsbG8gd29ybGQ="}),
        "not a PNG",
    );
    refused(serde_json::json!({"object": "cup", "png": ""}), "empty");
    refused(
        serde_json::json!({"object": "cup", "width": 64, "height": 64, "pixels": [0.5, 0.5]}),
        "holds 2",
    );
    refused(
        serde_json::json!({"object": "cup", "width": 64, "height": 64, "pixels": []}),
        "empty",
    );
    refused(
        serde_json::json!({"object": "cup", "pixels": [0.5]}),
        "'width' and 'height'",
    );
    refused(
        serde_json::json!({"object": "cup", "width": 4000, "height": 4000, "pixels": [0.5]}),
        "16 to 1024",
    );
    refused(
        serde_json::json!({"object": "cup", "width": 32, "height": 32, "pixels": vec![0.1; 1024]}),
        "learned on 64 × 64 images",
    );
    let mut hot = pixels.clone();
    hot[5] = 3.0;
    refused(
        serde_json::json!({"object": "cup", "width": 64, "height": 64, "pixels": hot}),
        "pixel 5 is 3",
    );
    refused(serde_json::json!({"object": "cup"}), "no image");
    refused(
        serde_json::json!({"object": "cup", "png": "AA==", "pixels": [0.1]}),
        "not both",
    );
    refused(
        serde_json::json!({"object": "cup", "colour": true}),
        "aspect query: unknown field",
    );
    // Noise: thousands of edgels, refused before any matching when the model is large.
    let many = vec![(
        AspectObject::Cup,
        Some(Arc::new(AspectModel {
            chains: vec![plate_model(AspectObject::Cup, &learn).chains[0].clone(); 6000],
            ..plate_model(AspectObject::Cup, &learn)
        })),
    )];
    let noise: Vec<f64> = (0..4096)
        .map(|i| {
            if ((i % 64) / 5 + (i / 64) / 5) % 2 == 0 {
                0.9
            } else {
                0.1
            }
        })
        .collect();
    let e = ask(
        &many,
        &learn,
        &serde_json::json!({"object": "cup", "width": 64, "height": 64, "pixels": noise}),
    )
    .unwrap_err();
    assert!(e.contains("too many to match"), "{e}");
    let big = png_b64(2000, &vec![0.5; 2000 * 2000]);
    refused(
        serde_json::json!({"object": "cup", "png": big}),
        "2000 × 2000",
    );
    assert!(serve::answer(&models, &learn, b"\xff\xfe").is_err());
}
