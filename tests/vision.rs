//! Seed 004's aspect recognition over real processes: `vision-quick` renders, learns and
//! scores on two worker processes; the learned models beat the random guess; the served
//! `aspect` policy answers a freshly rendered image (as raw pixels and as a PNG) exactly as
//! the library's estimate does with the served model, and refuses bad images with errors
//! that say what is wrong; a coordinator killed with -9 replays the same models and scores;
//! the report draws the constellations.

mod common;

use std::time::Duration;

use common::*;
use nalgebra::Vector3;
use prehend_learn::aspect_learning::{edge_params, estimate, from_model};
use prehend_learn::edgel::EdgelMap;
use prehend_learn::steerable::Gray;
use prehend_protocol::kinds::vision::{AspectLearnParams, AspectModel, AspectObject};
use prehend_sim::kinds::vision::aspect::{AspectCamera, aspect_scene, render_aspect};
use rand::SeedableRng;
use serde_json::{Value, json};

fn png_base64(size: u32, pixels: &[f32]) -> String {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, size, size);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let data: Vec<u8> = pixels.iter().map(|p| (p * 255.0).round() as u8).collect();
        enc.write_header().unwrap().write_image_data(&data).unwrap();
    }
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

#[test]
fn aspect_models_are_learned_served_and_replayed() {
    let mut c = Cluster::new();
    c.start_coordinator(&[]);
    c.start_worker("w0", &[]);
    c.start_worker("w1", &[]);
    c.wait_workers(2);
    let id = c.submit("vision-quick");
    let status = c.wait_done(&id, Duration::from_secs(600));
    assert_eq!(status["failed"], 0, "{status}");
    let results = c.results(&id);
    // Six aspect items; part (a): 32 data items, 3 learning items and up to 5 test trials per
    // prism (fewer where a learner has no recommendation; the blind policy always runs); the
    // haptic experiment inside it: haptic-quick's items, with one lift/shake trial per group
    // of identical learned test episodes.
    let n = results.len();
    let in_phase = |name: &str| results.iter().filter(|r| r["phase"] == name).count();
    assert_eq!(in_phase("aspect"), 6);
    assert_eq!(in_phase("grasp data"), 32);
    assert_eq!(in_phase("grasp learn"), 3);
    // (and the report's drawing item)
    assert!(
        (32 + 1..=5 * 32 + 1).contains(&in_phase("grasp test")),
        "{n} items"
    );
    let h = prehend_protocol::kinds::haptic::HapticParams::quick();
    let haptic = in_phase("haptic models") + in_phase("haptic learning") + in_phase("haptic test");
    assert_eq!(in_phase("haptic models") as u64, h.model_phase_trials());
    assert_eq!(
        in_phase("haptic learning") as u64,
        h.learning_phase_trials()
    );
    let fixed = h.total_trials() as usize;
    assert!(
        (fixed..=fixed + h.shake_bound() as usize).contains(&haptic),
        "{haptic} haptic items"
    );
    assert_eq!(status["done"].as_u64(), Some(n as u64), "{status}");
    assert_exactly_once(&results, n);
    let s = &status["scores"];
    let score = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("{k}: {status}"));
    assert!(
        score("covered/filtered") >= 0.8 * score("tested"),
        "{status}"
    );
    for object in ["cup", "mug"] {
        let random = score(&format!("error_mean/{object}/random"));
        for method in ["filtered", "unfiltered"] {
            let e = score(&format!("error_mean/{object}/{method}"));
            assert!(
                e < random - 5.0,
                "{object} {method}: {e}° against random {random}°"
            );
        }
    }

    let served = served_body(&c, &id, "constellations");
    let cup: AspectModel = serde_json::from_value(served["objects"]["cup"].clone()).unwrap();
    assert_eq!(cup.chains.len() as f64, score("constellations/cup"));
    assert_eq!(cup.size, 96);

    // A fresh image of the cup, not in the data set.
    let scene = aspect_scene(AspectObject::Cup.family(), AspectObject::Cup.params()).unwrap();
    let cam = AspectCamera {
        size: 96,
        ..AspectCamera::default()
    };
    let truth = Vector3::new(0.3, 0.2, 0.9).normalize();
    let img = render_aspect(
        &scene,
        &cam,
        &truth,
        0.7,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(77),
    )
    .unwrap();
    // 8-bit levels, so that the PNG carries the same image.
    let pixels: Vec<f32> = img
        .intensity
        .iter()
        .map(|p| (p.clamp(0.0, 1.0) * 255.0).round() / 255.0)
        .collect();
    let learn = AspectLearnParams {
        edge_sigma: cup.edge_sigma,
        edge_threshold: cup.edge_threshold,
        ..builtin_learn()
    };
    let gray = Gray::new(96, 96, pixels.clone()).unwrap();
    let mine = estimate(
        &from_model(&cup),
        &EdgelMap::new(&gray, &edge_params(&learn)).unwrap(),
        &learn,
    );

    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let s = c.session().await;
        let raw = json!({"object": "cup", "width": 96, "height": 96, "pixels": pixels});
        let answer: Value = serde_json::from_slice(
            &ask_policy(&s, &id, "aspect", &raw.to_string())
                .await
                .unwrap(),
        )
        .unwrap();
        let png = json!({"object": "cup", "png": png_base64(96, &pixels)});
        let from_png: Value = serde_json::from_slice(
            &ask_policy(&s, &id, "aspect", &png.to_string())
                .await
                .unwrap(),
        )
        .unwrap();
        assert_eq!(answer, from_png);
        match &mine {
            None => assert_eq!(answer["covered"], false, "{answer}"),
            Some(e) => {
                assert_eq!(answer["covered"], true, "{answer}");
                assert_eq!(answer["observed"], e.observed as u64);
                let served = answer["aspects"].as_array().unwrap();
                assert_eq!(served.len(), e.aspects.len());
                for (a, (v, ln)) in served.iter().zip(&e.aspects) {
                    for k in 0..3 {
                        assert!((a["aspect"][k].as_f64().unwrap() - v[k]).abs() < 1e-12);
                    }
                    assert!((a["log_density"].as_f64().unwrap() - ln).abs() < 1e-9);
                }
            }
        }
        let small: Vec<f32> = pixels[..64 * 64].to_vec();
        for (q, needle) in [
            (
                json!({"object": "cup", "png": "bm90IGEgcG5n"}),
                "not a PNG image",
            ),
            (
                json!({"object": "cup", "width": 96, "height": 96, "pixels": [0.5, 0.5]}),
                "holds 2",
            ),
            (
                json!({"object": "cup", "width": 96, "height": 96, "pixels": []}),
                "empty",
            ),
            (
                json!({"object": "cup", "width": 5000, "height": 96, "pixels": [0.5]}),
                "16 to 1024",
            ),
            (
                json!({"object": "cup", "width": 64, "height": 64, "pixels": small}),
                "learned on 96 × 96",
            ),
            (
                json!({"object": "teapot", "png": "AA=="}),
                "no object 'teapot'",
            ),
        ] {
            let e = ask_policy(&s, &id, "aspect", &q.to_string())
                .await
                .unwrap_err();
            assert!(e.contains(needle), "{needle}: {e}");
        }
        let e = ask_policy(&s, &id, "aspect", "{not json")
            .await
            .unwrap_err();
        assert!(
            e.contains("aspect query: ") && e.contains("expected JSON"),
            "{e}"
        );
    });

    let orientation = orientation_policy(&c, &id, &status);

    // A coordinator killed with -9 replays the same models and scores.
    c.coordinator.as_mut().unwrap().kill9();
    c.start_coordinator(&[]);
    assert_eq!(served_body(&c, &id, "constellations"), served);
    assert_eq!(served_body(&c, &id, "orientation"), orientation);
    assert_eq!(c.status(&id).unwrap()["scores"], status["scores"]);

    let out = c.dir.path().join("report");
    let o = c.cli(&["report", &id, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("paired two-tailed t-test"), "{md}");
    assert!(
        md.contains("Part (a): hand orientation and grasp type"),
        "{md}"
    );
    for png in [
        "aspect_errors.png",
        "constellations.png",
        "grasp_scores.png",
        "orientation_features.png",
        "haptic_learning_curves.png",
    ] {
        assert!(
            std::fs::metadata(out.join(png)).unwrap().len() > 1000,
            "{png}"
        );
    }
}

/// The learning settings of `vision-quick`.
fn builtin_learn() -> AspectLearnParams {
    let spec = prehend_protocol::experiment::builtin("vision-quick").unwrap();
    match spec.params {
        prehend_protocol::kinds::KindParams::Vision(v) => v.vision.learn,
        _ => unreachable!(),
    }
}

/// Part (a) of vision-quick: every arm is scored on both prism families; the served
/// `orientation` policy answers a fresh prism image (raw and PNG alike) as the library's
/// learners rebuilt from the served model do, and refuses bad images saying why. Returns the
/// served model.
fn orientation_policy(c: &Cluster, id: &str, status: &Value) -> Value {
    use prehend_learn::kinds::vision::{learners, recommend, texel_field};
    use prehend_protocol::grasp::ObjectFamily;
    use prehend_protocol::kinds::vision::{OrientationModel, PrismView, image_seed};

    let s = &status["scores"];
    for family in ["rect-prism", "tri-prism"] {
        for arm in [
            "native-2f",
            "native-3f",
            "vision",
            "vision-3f",
            "learned-blind",
            "learned-primed",
            "oracle",
        ] {
            let k = format!("grasp/mean_score/{arm}/{family}");
            assert!(s[&k].as_f64().is_some(), "{k}: {status}");
        }
    }
    // The blind policy, on the haptic experiment's own test (free-force reward), beats the
    // random native controller, as seed 000's Fig. 9b has it.
    assert!(
        s["haptic/mean_score/learned/tri-prism"].as_f64().unwrap()
            > s["haptic/mean_score/native/tri-prism"].as_f64().unwrap(),
        "{status}"
    );
    // The premise (seed 000's Fig. 16, under unit contact forces): on triangular prisms the
    // 3-finger grasp scores far better; on rectangular ones more 2-finger grasps exceed 0.7.
    let at = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("{k}: {status}"));
    assert!(
        at("grasp/mean_score/native-3f/tri-prism")
            > at("grasp/mean_score/native-2f/tri-prism") + 0.1,
        "{status}"
    );
    assert!(
        at("grasp/above_0.7/native-2f/rect-prism")
            > at("grasp/above_0.7/native-3f/rect-prism") + 0.1,
        "{status}"
    );
    assert!(s.get("grasp/failed/data").is_none(), "{status}");

    let body = served_body(c, id, "orientation");
    let model: OrientationModel = serde_json::from_value(body["model"].clone()).unwrap();
    assert_eq!(model.size, 64);
    assert_eq!(
        model.features[1].len() as f64,
        s["grasp/features/three-finger"].as_f64().unwrap()
    );

    // A prism the experiment never drew, rendered as its learner sees prisms.
    let seed = 987_654;
    let (prism_params, pose) =
        prehend_sim::kinds::vision::view_grasps::draw(ObjectFamily::TriPrism, seed).unwrap();
    let view = PrismView {
        family: ObjectFamily::TriPrism,
        params: prism_params,
        yaw: pose.yaw,
        seed: image_seed(seed),
    };
    let img = prehend_sim::kinds::vision::view_grasps::render(&view, 64).unwrap();
    let pixels: Vec<f32> = img
        .intensity
        .iter()
        .map(|p| (p.clamp(0.0, 1.0) * 255.0).round() / 255.0)
        .collect();
    let gray = Gray::new(64, 64, pixels.clone()).unwrap();
    let field = texel_field(&gray, &model.learn.scales).unwrap();
    let mine: Vec<_> = learners(&model)
        .unwrap()
        .iter()
        .map(|l| recommend(l, &field))
        .collect();

    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let session = c.session().await;
        let raw = json!({"width": 64, "height": 64, "pixels": pixels});
        let answer: Value = serde_json::from_slice(
            &ask_policy(&session, id, "orientation", &raw.to_string())
                .await
                .unwrap(),
        )
        .unwrap();
        let png = json!({"png": png_base64(64, &pixels)});
        let from_png: Value = serde_json::from_slice(
            &ask_policy(&session, id, "orientation", &png.to_string())
                .await
                .unwrap(),
        )
        .unwrap();
        assert_eq!(answer, from_png);
        for (name, r) in ["two-finger", "three-finger"].iter().zip(&mine) {
            let served = &answer["types"][name];
            match r {
                None => assert!(served.is_null(), "{answer}"),
                Some(r) => {
                    assert!((served["yaw"].as_f64().unwrap() - r.yaw).abs() < 1e-12);
                    assert_eq!(served["expected_mu0"].as_f64(), r.expected_mu0);
                }
            }
        }
        // The chosen type is the one expecting the lower μ₀.
        if let (Some(a), Some(b)) = (mine[0], mine[1]) {
            let expected = |m: Option<f64>| m.unwrap_or(2.0);
            let lower = if expected(a.expected_mu0) < expected(b.expected_mu0) {
                "two-finger"
            } else {
                "three-finger"
            };
            assert_eq!(answer["grasp"], lower, "{answer}");
        }
        assert_eq!(answer["recommended"], mine.iter().any(Option::is_some));

        let small: Vec<f32> = pixels[..32 * 32].to_vec();
        for (q, needle) in [
            (json!({"png": "bm90IGEgcG5n"}), "not a PNG image"),
            (json!({"png": ""}), "empty"),
            (
                json!({"width": 64, "height": 64, "pixels": [0.5, 0.5]}),
                "holds 2",
            ),
            (json!({"width": 64, "height": 64, "pixels": []}), "empty"),
            (
                json!({"width": 5000, "height": 64, "pixels": [0.5]}),
                "16 to 1024",
            ),
            (
                json!({"width": 32, "height": 32, "pixels": small}),
                "learned on 64 × 64",
            ),
            (
                json!({"width": 1, "height": 1, "pixels": [7.0]}),
                "16 to 1024",
            ),
            (json!({"image": "x"}), "orientation query: "),
        ] {
            let e = ask_policy(&session, id, "orientation", &q.to_string())
                .await
                .unwrap_err();
            assert!(e.contains(needle), "{needle}: {e}");
        }
    });
    body
}
