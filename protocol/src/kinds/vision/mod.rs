//! `vision`: seed 004's aspect recognition (part A). Per object, one item trains on the whole
//! rendered data set (the served model) and one item per split learns on the split's training
//! images and scores the filtered, unfiltered and random methods on its test images.

mod aspect;
mod grasp;
pub use aspect::*;
pub use grasp::*;

use serde::{Deserialize, Serialize};

use super::{Builtin, KindParams, Params, check_int};
use crate::ProtocolError;
use crate::kinds::haptic::HapticParams;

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
    /// Part (a), seed 000's orientation and grasp type (`[vision.grasp]`); absent: not run.
    pub grasp: Option<Box<GraspVisionTable>>,
}

/// `[vision.grasp]`: seed 000's choice of hand orientation and grasp type from an image of a
/// rectangular or triangular prism, with 2-fold cross-validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraspVisionTable {
    /// Prisms per family (rect- and tri-prism); odd and even ones make the two folds.
    pub objects: u32,
    /// Wrist yaws per prism in the data, evenly over a full turn.
    pub yaws: u32,
    /// The image's side, pixels.
    pub size: u32,
    pub learn: OrientationSettings,
    /// The haptic experiment run inside this one, whose learned policies make the blind and
    /// the vision-primed arms (`[vision.grasp.haptic]`, the `[haptic]` table's keys).
    pub haptic: HapticParams,
}

impl Default for GraspVisionTable {
    fn default() -> Self {
        Self {
            objects: 60,
            yaws: 24,
            size: 64,
            learn: OrientationSettings::default(),
            haptic: HapticParams::default(),
        }
    }
}

/// Learning items of part (a): one per fold, and the served model's.
pub const GRASP_FOLDS: u32 = 2;
/// Test grasps per prism: vision's choice, each grasp type from its recommended yaw, the
/// blind learned policy and the policy primed by vision.
pub const TEST_ARMS: u64 = 5;

impl GraspVisionTable {
    /// Every item part (a) plans at most: a data item per prism, the learning items, five
    /// test grasps per prism and the report's drawing item, and the haptic experiment inside.
    pub fn total(&self) -> u64 {
        let prisms = 2 * u64::from(self.objects);
        let haptic = self.haptic.total_trials() + self.haptic.shake_bound();
        prisms + u64::from(GRASP_FOLDS) + 1 + TEST_ARMS * prisms + 1 + haptic
    }

    fn validate(&self) -> Result<(), ProtocolError> {
        check_int("vision.grasp", "objects", self.objects, 4, 2000)?;
        check_int("vision.grasp", "yaws", self.yaws, 4, 72)?;
        check_int(
            "vision.grasp",
            "size",
            self.size,
            SIZE_RANGE.0,
            SIZE_RANGE.1,
        )?;
        self.learn
            .validate()
            .map_err(|e| ProtocolError::Spec(format!("[vision.grasp.learn] {e}")))?;
        self.haptic
            .validate()
            .map_err(|e| ProtocolError::Spec(format!("[vision.grasp.haptic] {e}")))
    }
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
            grasp: None,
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
        if (t.objects.is_empty() && t.grasp.is_none()) || distinct.len() != t.objects.len() {
            return Err(ProtocolError::Spec(
                "[vision] objects must name cup, block, mug or spray-bottle, each once (none only with [vision.grasp])".into(),
            ));
        }
        check_int("vision", "images", t.images, 100, 20_000)?;
        check_int("vision", "size", t.size, 32, 512)?;
        check_int("vision", "splits", t.splits, 1, 100)?;
        check_int("vision", "test_images", t.test_images, 1, t.images / 2)?;
        if let Some(g) = &t.grasp {
            g.validate()?;
        }
        if t.objects.is_empty() {
            return Ok(());
        }
        t.item(0, Some(0), 0, 0)
            .validate()
            .map_err(|e| ProtocolError::Spec(format!("[vision.learn] {e}")))
    }
    fn total(&self) -> u64 {
        self.vision.objects.len() as u64 * self.vision.per_object()
            + self.vision.grasp.as_ref().map_or(0, |g| g.total())
    }
}

pub static BUILTINS: &[Builtin] = &[
    Builtin {
        name: "vision-quick",
        doc: "aspect recognition on the cup and the mug: 400 rendered images each, 2 splits of 50 test images, 96 × 96 pixels; grasp choice from images of 16 rect- and 16 tri-prisms, one pass, against the blind policy of haptic-quick run inside",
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
                    grasp: Some(Box::new(GraspVisionTable {
                        objects: 16,
                        learn: OrientationSettings {
                            passes: 1,
                            ..OrientationSettings::default()
                        },
                        haptic: HapticParams::quick(),
                        ..GraspVisionTable::default()
                    })),
                },
            })
        },
    },
    Builtin {
        name: "vision-full",
        doc: "seed 004's protocol: cup, block, mug and spray bottle, 2,000 rendered images each, 10 splits of 100 test images; seed 000's grasp choice from images of 60 rect- and 60 tri-prisms, 2-fold cross-validation, against the blind policy of haptic-full run inside",
        params: || {
            KindParams::Vision(VisionParams {
                vision: VisionTable {
                    grasp: Some(Box::default()),
                    ..VisionTable::default()
                },
            })
        },
    },
];
