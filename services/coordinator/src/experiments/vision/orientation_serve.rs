//! The `orientation` policy (part (a)): an image of a prism from above in, the wrist yaw and
//! grasp type to grasp it with out.
//!
//! Query (JSON): `{"png": "<base64 PNG>"}` or `{"width": W, "height": H, "pixels": [...]}`
//! (row-major intensities in [0, 1]), as the `aspect` policy takes them, of the size the model
//! was learned on, seen as the experiment's camera sees a prism (`prehend prism-image` renders
//! one). The answer: `{"recommended", "grasp", "yaw", "yaw_deg", "expected_mu0", "confidence":
//! {"ksd", "kappa", "strength"}, "types": {"two-finger": {...} | null, "three-finger": ...},
//! "features": [n2, n3]}`; `recommended` is false, and `grasp` null, when no learned feature
//! responds to the image. The yaw is the wrist's about the vertical, in the frame the image's
//! prism yaw is drawn in (rad, in [0, 2π)).

use std::sync::Arc;

use prehend_learn::orientation_learning::OrientationLearner;
use prehend_protocol::ErrorReply;
use prehend_protocol::kinds::vision::{GraspType, OrientationModel, Recommended};
use serde::Deserialize;
use serde_json::{Value, json};

use super::grasp::choose;
use super::serve::{bad, image};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Query {
    png: Option<String>,
    width: Option<u32>,
    height: Option<u32>,
    pixels: Option<Vec<f64>>,
}

/// A learner per grasp type built once from the served model, with the image size and filter
/// scales it was learned with.
pub struct Served {
    pub size: u32,
    pub scales: Vec<f64>,
    pub learners: Vec<OrientationLearner>,
}

impl Served {
    pub fn new(model: &OrientationModel) -> Result<Self, String> {
        let learners = prehend_learn::kinds::vision::learners(model).map_err(|e| e.to_string())?;
        Ok(Self {
            size: model.size,
            scales: model.learn.scales.clone(),
            learners,
        })
    }
}

fn recommended_json(r: &Recommended) -> Value {
    json!({
        "yaw": r.yaw,
        "yaw_deg": r.yaw.to_degrees(),
        "expected_mu0": r.expected_mu0,
        "confidence": {"ksd": r.ksd, "kappa": r.kappa, "strength": r.strength},
    })
}

pub fn answer(served: Option<Arc<Served>>, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
    let q: Query = crate::experiments::policy_query(
        "orientation",
        query,
        r#"{"png": ...} or {"width": ..., "height": ..., "pixels": [...]}"#,
    )?;
    let Some(served) = served else {
        return Err(ErrorReply::new(
            "unavailable",
            "the orientation model is still being learned",
        ));
    };
    let img = image(q.png, q.width, q.height, q.pixels)?;
    let size = served.size as usize;
    if (img.width, img.height) != (size, size) {
        return Err(bad(format!(
            "the image is {} × {} pixels; the orientation model was learned on {size} × {size} images",
            img.width, img.height
        )));
    }
    let field = prehend_learn::kinds::vision::texel_field(&img, &served.scales)
        .map_err(|e| bad(e.to_string()))?;
    let per_type: Vec<Option<Recommended>> = served
        .learners
        .iter()
        .map(|l| prehend_learn::kinds::vision::recommend(l, &field))
        .collect();
    let chosen = choose(&per_type);
    let best = chosen.and_then(|g| per_type[g.index()]);
    let mut types = serde_json::Map::new();
    for g in GraspType::ALL {
        types.insert(
            g.name().into(),
            per_type[g.index()]
                .as_ref()
                .map_or(Value::Null, recommended_json),
        );
    }
    let mut out = json!({
        "recommended": best.is_some(),
        "grasp": chosen.map(GraspType::name),
        "types": types,
        "features": served.learners.iter().map(|l| l.features.len()).collect::<Vec<_>>(),
    });
    if let (Some(b), Some(map)) = (best, out.as_object_mut())
        && let Value::Object(fields) = recommended_json(&b)
    {
        map.extend(fields);
    }
    Ok(out.to_string().into_bytes())
}
