//! `vision`: seed 004's aspect recognition (part A). Per object, one item trains on the whole
//! rendered data set (the served model) and one item per split learns on the split's training
//! images and scores the filtered, unfiltered and random methods on its test images.

use serde::{Deserialize, Serialize};

use super::{Builtin, KindParams, Params, check_int};
use crate::ProtocolError;
use crate::vision::{AspectLearnParams, AspectObject, AspectSpec};

/// The `[vision]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionTable {
    /// Any of `cup`, `block`, `mug`, `spray-bottle`, each once.
    pub objects: Vec<AspectObject>,
    /// Image/aspect pairs per object, and the image side (pixels).
    pub images: u32,
    pub size: u32,
    /// Independent splits per object, each holding out `test_images` at random.
    pub splits: u32,
    pub test_images: u32,
    pub learn: AspectLearnParams,
}

impl Default for VisionTable {
    /// The paper's protocol: about 2,000 pairs per object, 10 splits of 100 test images.
    fn default() -> Self {
        Self {
            objects: AspectObject::ALL.to_vec(),
            images: 2000,
            size: 128,
            splits: 10,
            test_images: 100,
            learn: AspectLearnParams::default(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionParams {
    #[serde(default)]
    pub vision: VisionTable,
}

impl VisionTable {
    /// Items per object: the model item, then one per split.
    pub fn per_object(&self) -> u64 {
        1 + u64::from(self.splits)
    }

    /// The spec of the item for `object` (an index into `objects`) and `split` (`None`: the
    /// model item), with the object's data seed and the split's seed.
    pub fn item(&self, object: usize, split: Option<u32>, data_seed: u64, seed: u64) -> AspectSpec {
        AspectSpec {
            object: self.objects[object],
            images: self.images,
            size: self.size,
            data_seed,
            split,
            test_images: self.test_images,
            seed,
            learn: self.learn.clone(),
        }
    }
}

impl Params for VisionParams {
    fn validate(&self) -> Result<(), ProtocolError> {
        let t = &self.vision;
        let mut distinct = t.objects.clone();
        distinct.sort();
        distinct.dedup();
        if t.objects.is_empty() || distinct.len() != t.objects.len() {
            return Err(ProtocolError::Spec(
                "[vision] objects must name cup, block, mug or spray-bottle, each once".into(),
            ));
        }
        check_int("vision", "images", t.images, 100, 20_000)?;
        check_int("vision", "size", t.size, 32, 512)?;
        check_int("vision", "splits", t.splits, 1, 100)?;
        check_int("vision", "test_images", t.test_images, 1, t.images / 2)?;
        t.item(0, Some(0), 0, 0)
            .validate()
            .map_err(|e| ProtocolError::Spec(format!("[vision.learn] {e}")))
    }
    fn total(&self) -> u64 {
        self.vision.objects.len() as u64 * self.vision.per_object()
    }
}

pub static BUILTINS: &[Builtin] = &[
    Builtin {
        name: "vision-quick",
        doc: "aspect recognition on the cup and the mug: 400 rendered images each, 2 splits of 50 test images, 96 × 96 pixels",
        params: || {
            KindParams::Vision(VisionParams {
                vision: VisionTable {
                    objects: vec![AspectObject::Cup, AspectObject::Mug],
                    images: 400,
                    size: 96,
                    splits: 2,
                    test_images: 50,
                    learn: AspectLearnParams {
                        link_min: 8.0,
                        link_max: 34.0,
                        neighbour_deg: 20.0,
                        max_samples: 800,
                        ..AspectLearnParams::default()
                    },
                },
            })
        },
    },
    Builtin {
        name: "vision-full",
        doc: "seed 004's protocol: cup, block, mug and spray bottle, 2,000 rendered images each, 10 splits of 100 test images",
        params: || KindParams::Vision(VisionParams::default()),
    },
];
