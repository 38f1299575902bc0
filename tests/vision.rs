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
use prehend_protocol::vision::{AspectLearnParams, AspectModel, AspectObject};
use prehend_sim::aspect::{AspectCamera, aspect_scene, render_aspect};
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
    assert_exactly_once(&results, 6);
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
        assert!(e.contains("an aspect query is JSON"), "{e}");
    });

    // A coordinator killed with -9 replays the same models and scores.
    c.coordinator.as_mut().unwrap().kill9();
    c.start_coordinator(&[]);
    assert_eq!(served_body(&c, &id, "constellations"), served);
    assert_eq!(c.status(&id).unwrap()["scores"], status["scores"]);

    let out = c.dir.path().join("report");
    let o = c.cli(&["report", &id, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("paired two-tailed t-test"), "{md}");
    for png in ["aspect_errors.png", "constellations.png"] {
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
