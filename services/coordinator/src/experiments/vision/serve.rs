//! The `aspect` policy: an image of one of the experiment's objects in, its aspect out.
//!
//! Query (JSON): `{"object": "mug", "png": "<base64 PNG>"}` (grey, grey + alpha, RGB or RGBA,
//! 8 or 16 bits; colour is read as luminance), or `{"object": "mug", "width": W, "height": H,
//! "pixels": [...]}` (row-major intensities in [0, 1]). Images are 16 to 1024 pixels a side.
//! Images must have the size the model was learned on (the experiment's `size`).
//! The answer: `{"object", "covered", "observed", "aspects": [{"aspect": [x, y, z],
//! "log_density"}], "constellations"}`, the aspects best first (unit vectors from the object
//! to the camera in the object's frame); `covered` is false, and `aspects` empty, when no
//! learned constellation is observed in the image.

use std::sync::Arc;

use base64::Engine;
use prehend_learn::aspect_learning::{edge_params, estimate, from_model};
use prehend_learn::edgel::EdgelMap;
use prehend_learn::steerable::Gray;
use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::excerpt;
use prehend_protocol::kinds::vision::{AspectLearnParams, AspectModel, AspectObject};
use serde::Deserialize;
use serde_json::json;

/// Image sides the policy accepts (pixels).
pub const SIDES: std::ops::RangeInclusive<u32> = 16..=1024;
/// Edgels × constellations one query may match (about a tenth of a second).
pub const WORK_BUDGET: usize = 2_000_000;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Query {
    object: String,
    png: Option<String>,
    width: Option<u32>,
    height: Option<u32>,
    pixels: Option<Vec<f64>>,
}

pub fn bad(m: impl Into<String>) -> ErrorReply {
    ErrorReply::bad_request(m)
}

fn check_sides(width: u32, height: u32) -> Result<(), ErrorReply> {
    if SIDES.contains(&width) && SIDES.contains(&height) {
        Ok(())
    } else {
        Err(bad(format!(
            "the image is {width} × {height} pixels; each side must be 16 to 1024"
        )))
    }
}

/// Decodes a base64 PNG into grey intensities in [0, 1].
pub fn decode_png(b64: &str) -> Result<Gray, ErrorReply> {
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(b64.trim())
        .map_err(|e| bad(format!("'png' is not base64: {e}")))?;
    if bytes.is_empty() {
        return Err(bad("the PNG is empty"));
    }
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder
        .read_info()
        .map_err(|e| bad(format!("not a PNG image: {e}")))?;
    let info = reader.info();
    check_sides(info.width, info.height)?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| bad(format!("the PNG does not decode: {e}")))?;
    let (w, h) = (frame.width as usize, frame.height as usize);
    let depth = match frame.bit_depth {
        png::BitDepth::Sixteen => 2,
        _ => 1,
    };
    let channels = frame.color_type.samples();
    let sample = |i: usize| -> f64 {
        if depth == 2 {
            f64::from(u16::from_be_bytes([buf[2 * i], buf[2 * i + 1]])) / 65535.0
        } else {
            f64::from(buf[i]) / 255.0
        }
    };
    let pixels = (0..w * h)
        .map(|p| {
            let s = p * channels;
            let v = match frame.color_type {
                png::ColorType::Rgb | png::ColorType::Rgba => {
                    0.2126 * sample(s) + 0.7152 * sample(s + 1) + 0.0722 * sample(s + 2)
                }
                _ => sample(s),
            };
            v as f32
        })
        .collect();
    Gray::new(w, h, pixels).map_err(|e| bad(e.to_string()))
}

fn raw(width: Option<u32>, height: Option<u32>, pixels: Vec<f64>) -> Result<Gray, ErrorReply> {
    let (Some(w), Some(h)) = (width, height) else {
        return Err(bad(
            "a raw image needs 'width' and 'height' with its 'pixels'",
        ));
    };
    check_sides(w, h)?;
    let n = w as usize * h as usize;
    if pixels.len() != n {
        return Err(bad(format!(
            "a {w} × {h} image has {n} pixels; 'pixels' holds {}",
            pixels.len()
        )));
    }
    if let Some(i) = pixels.iter().position(|p| !(0.0..=1.0).contains(p)) {
        return Err(bad(format!(
            "pixel {i} is {}; intensities are in [0, 1]",
            pixels[i]
        )));
    }
    Gray::new(
        w as usize,
        h as usize,
        pixels.iter().map(|p| *p as f32).collect(),
    )
    .map_err(|e| bad(e.to_string()))
}

/// Reads a query's image: base64 PNG bytes, or a raw row-major array of intensities.
pub fn image(
    png: Option<String>,
    width: Option<u32>,
    height: Option<u32>,
    pixels: Option<Vec<f64>>,
) -> Result<Gray, ErrorReply> {
    match (png, pixels) {
        (Some(_), Some(_)) => Err(bad("send 'png' or 'pixels', not both")),
        (Some(b64), None) => decode_png(&b64),
        (None, Some(pixels)) if pixels.is_empty() => Err(bad("the image is empty")),
        (None, Some(pixels)) => raw(width, height, pixels),
        (None, None) => Err(bad(
            "no image: send 'png' (base64 PNG bytes) or 'width', 'height' and 'pixels'",
        )),
    }
}

pub fn answer(
    models: &[(AspectObject, Option<Arc<AspectModel>>)],
    learn: &AspectLearnParams,
    query: &[u8],
) -> Result<Vec<u8>, ErrorReply> {
    let q: Query = crate::experiments::policy_query(
        "aspect",
        query,
        r#"{"object": ..., "png": ...} or {"object": ..., "width": ..., "height": ..., "pixels": [...]}"#,
    )?;
    let names: Vec<&str> = models.iter().map(|(o, _)| o.name()).collect();
    let Some((object, model)) = models.iter().find(|(o, _)| o.name() == q.object) else {
        return Err(ErrorReply::not_found(format!(
            "this experiment has no object '{}'; it has: {}",
            excerpt(&q.object),
            names.join(", ")
        )));
    };
    let Some(model) = model else {
        return Err(ErrorReply::new(
            "unavailable",
            format!("the {} model is still being learned", object.name()),
        ));
    };
    let img = image(q.png, q.width, q.height, q.pixels)?;
    if (img.width, img.height) != (model.size as usize, model.size as usize) {
        return Err(bad(format!(
            "the image is {} × {} pixels; the {} model was learned on {} × {} images",
            img.width,
            img.height,
            object.name(),
            model.size,
            model.size
        )));
    }
    let params = AspectLearnParams {
        edge_sigma: model.edge_sigma,
        edge_threshold: model.edge_threshold,
        ..learn.clone()
    };
    let edges = EdgelMap::new(&img, &edge_params(&params)).map_err(|e| bad(e.to_string()))?;
    // A query is answered in the coordinator's serve loop: bound its matching work (an image
    // of the object has a few hundred edgels; noise can have thousands).
    let work = edges.edges().len() * model.chains.len().max(1);
    if work > WORK_BUDGET {
        return Err(bad(format!(
            "the image has {} edgels, too many to match {} constellations in one query (at most {} edgels × constellations); is it an image of the object?",
            edges.edges().len(),
            model.chains.len(),
            WORK_BUDGET
        )));
    }
    let found = estimate(&from_model(model), &edges, &params);
    let (aspects, observed) = match &found {
        Some(e) => (
            e.aspects
                .iter()
                .map(|(a, ln)| json!({"aspect": [a.x, a.y, a.z], "log_density": ln}))
                .collect::<Vec<_>>(),
            e.observed,
        ),
        None => (Vec::new(), 0),
    };
    Ok(json!({
        "object": object.name(),
        "covered": found.is_some(),
        "observed": observed,
        "aspects": aspects,
        "constellations": model.chains.len(),
    })
    .to_string()
    .into_bytes())
}
