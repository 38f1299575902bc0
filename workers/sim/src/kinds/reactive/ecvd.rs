//! Early-cognitive-vision descriptors (seed 002): short 3D edge segments along the visible edges
//! of the object and the clutter, as a stereo camera would reconstruct them.
//!
//! The edges come from the colliders' own geometry, not from images: a box's twelve edges, a
//! convex polyhedron's edges between faces that meet at more than [`CREASE_RAD`], a cylinder's
//! two rims and the two lines of its side that outline it from the viewpoint (its occluding
//! contour), and the parts of a compound. Each edge is cut into segments of at most
//! [`EcvdConfig::segment`]; a segment is seen when a ray from *both* eyes of a stereo view
//! reaches its midpoint unobstructed (stereo needs both) within the camera's field of view
//! (a cylinder's outline, which each eye has its own of, from the view's centre).
//! Whatever stands in the way hides it, the hand included. Seen segments get position and
//! direction noise and random dropout. Several views accumulate: a segment seen from any of
//! them is kept once, with the first view's noise.

use ::nalgebra::{Isometry3, Vector3};
use prehend_learn::axial::standard_normal;
use prehend_learn::fields::Ecvd;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use crate::convert::{from_rapier, pose_from_rapier, to_rapier};
use crate::scene::Scene;

/// Faces meeting at less than this angle make no edge.
pub const CREASE_RAD: f64 = 0.35;
/// Segments around a cylinder's rim.
const RIM_SEGMENTS: usize = 24;

/// A stereo camera: two eyes looking at `target`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoView {
    pub left: Vector3<f64>,
    pub right: Vector3<f64>,
    pub target: Vector3<f64>,
    /// Full field of view, radians (a cone about the line of sight).
    pub fov: f64,
}

impl StereoView {
    /// Eyes `baseline` apart, centred at `eye`, the baseline horizontal and across the line of
    /// sight (a Videre-like head: 9 cm, 60°, by default in [`EcvdConfig`]'s users).
    pub fn new(eye: Vector3<f64>, target: Vector3<f64>, baseline: f64, fov: f64) -> Self {
        let sight = target - eye;
        let mut across = sight.cross(&Vector3::z());
        if across.norm() < 1e-9 {
            across = Vector3::x();
        }
        let half = 0.5 * baseline * across.normalize();
        Self {
            left: eye - half,
            right: eye + half,
            target,
            fov,
        }
    }

    fn centre(&self) -> Vector3<f64> {
        0.5 * (self.left + self.right)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EcvdConfig {
    /// Longest segment, m.
    pub segment: f64,
    /// A ray that stops this close to the midpoint still sees it, m.
    pub tolerance: f64,
    /// Standard deviation of the position error per axis, m.
    pub position_sigma: f64,
    /// Standard deviation of the direction error, radians.
    pub angle_sigma: f64,
    /// Probability that a seen segment is missed.
    pub dropout: f64,
}

impl Default for EcvdConfig {
    fn default() -> Self {
        Self {
            segment: 0.01,
            tolerance: 0.002,
            position_sigma: 0.002,
            angle_sigma: 0.05,
            dropout: 0.05,
        }
    }
}

impl EcvdConfig {
    pub const EXACT: Self = Self {
        segment: 0.01,
        tolerance: 0.002,
        position_sigma: 0.0,
        angle_sigma: 0.0,
        dropout: 0.0,
    };
}

/// Segments an edge of `length` is cut into: at most `segment` long (taken as at least 1 mm, so
/// that a zero, negative or NaN length cannot ask for unbounded work), at most 100,000.
fn pieces(length: f64, segment: f64) -> usize {
    let segment = if segment.is_nan() {
        0.01
    } else {
        segment.max(1e-3)
    };
    let n = (length / segment).ceil();
    if n.is_nan() {
        1
    } else {
        n.clamp(1.0, 1e5) as usize
    }
}

/// A descriptor and the collider whose edge it lies on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensed {
    pub ecvd: Ecvd,
    pub source: ColliderHandle,
}

/// The edges (world-frame end points) of collider `handle` as seen from `eye` (only a
/// cylinder's outline depends on it). Shapes other than cuboids, cylinders, convex polyhedra and
/// compounds of them have no edges here.
pub fn edges(scene: &Scene, handle: ColliderHandle, eye: &Vector3<f64>) -> Vec<[Vector3<f64>; 2]> {
    let Some(c) = scene.world.colliders.get(handle) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    shape_edges(c.shape(), &pose_from_rapier(c.position()), eye, &mut out);
    out
}

fn shape_edges(
    shape: &dyn Shape,
    pose: &Isometry3<f64>,
    eye: &Vector3<f64>,
    out: &mut Vec<[Vector3<f64>; 2]>,
) {
    let world = |p: Vector3<f64>| pose.transform_point(&p.into()).coords;
    if let Some(b) = shape.as_cuboid() {
        let h = from_rapier(b.half_extents);
        for axis in 0..3 {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            for (su, sv) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                let mut a = Vector3::zeros();
                a[u] = su * h[u];
                a[v] = sv * h[v];
                let (mut p, mut q) = (a, a);
                p[axis] = -h[axis];
                q[axis] = h[axis];
                out.push([world(p), world(q)]);
            }
        }
    } else if let Some(cyl) = shape.as_cylinder() {
        // parry's cylinders stand along their local y.
        let (hh, r) = (cyl.half_height as f64, cyl.radius as f64);
        let ring = |k: usize, y: f64| {
            let a = std::f64::consts::TAU * k as f64 / RIM_SEGMENTS as f64;
            world(Vector3::new(r * a.cos(), y, r * a.sin()))
        };
        for y in [-hh, hh] {
            for k in 0..RIM_SEGMENTS {
                out.push([ring(k, y), ring(k + 1, y)]);
            }
        }
        // The outline: the side's lines whose normal is across the line of sight.
        let local_eye = pose.inverse_transform_point(&(*eye).into()).coords;
        let flat = Vector3::new(local_eye.x, 0.0, local_eye.z);
        if flat.norm() > r {
            let toward = flat.normalize();
            let side = Vector3::new(-toward.z, 0.0, toward.x);
            // Tangent points from the eye to the circle.
            let d = flat.norm();
            let along = r * r / d;
            let off = r * (1.0 - (r / d).powi(2)).sqrt();
            for s in [-1.0, 1.0] {
                let p = toward * along + side * (s * off);
                out.push([
                    world(Vector3::new(p.x, -hh, p.z)),
                    world(Vector3::new(p.x, hh, p.z)),
                ]);
            }
        }
    } else if let Some(poly) = shape.as_convex_polyhedron() {
        let (points, faces) = (poly.points(), poly.faces());
        for e in poly.edges() {
            let n0 = from_rapier(faces[e.faces[0] as usize].normal);
            let n1 = from_rapier(faces[e.faces[1] as usize].normal);
            if n0.angle(&n1) < CREASE_RAD {
                continue;
            }
            let p = from_rapier(points[e.vertices[0] as usize]);
            let q = from_rapier(points[e.vertices[1] as usize]);
            out.push([world(p), world(q)]);
        }
    } else if let Some(compound) = shape.as_compound() {
        for (part_pose, part) in compound.shapes() {
            shape_edges(
                part.as_ref(),
                &(pose * pose_from_rapier(part_pose)),
                eye,
                out,
            );
        }
    }
}

/// Whether `p` is in view of `eye` (looking at `target` with full field of view `fov`) and a
/// ray from the eye reaches it unobstructed.
fn visible(
    query: &QueryPipeline,
    eye: &Vector3<f64>,
    target: &Vector3<f64>,
    fov: f64,
    p: &Vector3<f64>,
    tolerance: f64,
) -> bool {
    let ray = p - eye;
    let dist = ray.norm();
    if dist < 1e-9 || ray.angle(&(target - eye)) > 0.5 * fov {
        return false;
    }
    let dir = ray / dist;
    let r = Ray::new(to_rapier(eye), to_rapier(&dir));
    match query.cast_ray(&r, (dist + tolerance) as f32, true) {
        Some((_, toi)) => toi as f64 >= dist - tolerance,
        None => true,
    }
}

/// The descriptors of colliders `sources` seen from `views`; with `rng`, noisy (seed it from
/// the trial), else exact. Whatever stands in the way hides them.
pub fn sense(
    scene: &Scene,
    sources: &[ColliderHandle],
    views: &[StereoView],
    config: &EcvdConfig,
    rng: Option<&mut ChaCha8Rng>,
) -> Vec<Sensed> {
    let everything = |_: ColliderHandle, _: &Collider| true;
    sense_among(scene, sources, views, config, rng, &everything)
}

/// As [`sense`], but only the sources hide their own edges: an object's model as it was
/// learned, alone, whatever else stands in the scene now.
pub fn sense_alone(
    scene: &Scene,
    sources: &[ColliderHandle],
    views: &[StereoView],
    config: &EcvdConfig,
    rng: Option<&mut ChaCha8Rng>,
) -> Vec<Sensed> {
    let only_sources = |h: ColliderHandle, _: &Collider| sources.contains(&h);
    sense_among(scene, sources, views, config, rng, &only_sources)
}

fn sense_among(
    scene: &Scene,
    sources: &[ColliderHandle],
    views: &[StereoView],
    config: &EcvdConfig,
    mut rng: Option<&mut ChaCha8Rng>,
    occluders: &impl Fn(ColliderHandle, &Collider) -> bool,
) -> Vec<Sensed> {
    use rand::Rng;
    let query = scene.world.query_pipeline_with_filter(
        QueryFilter::default()
            .exclude_sensors()
            .predicate(occluders),
    );
    let mut out = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for (v, view) in views.iter().enumerate() {
        for (s, &source) in sources.iter().enumerate() {
            let cylinder = scene
                .world
                .colliders
                .get(source)
                .is_some_and(|c| c.shape().as_cylinder().is_some());
            for (e, [a, b]) in edges(scene, source, &view.centre()).into_iter().enumerate() {
                // A cylinder's outline (the edges past its rims) moves with the eye: it is
                // never the same segment in two views.
                let per_view = if cylinder && e >= 2 * RIM_SEGMENTS {
                    v
                } else {
                    usize::MAX
                };
                let length = (b - a).norm();
                if length < 1e-9 {
                    continue;
                }
                let dir = (b - a) / length;
                let pieces = pieces(length, config.segment);
                for k in 0..pieces {
                    let key = (per_view, s, e, k);
                    if seen.contains(&key) {
                        continue;
                    }
                    let mid = a + dir * (length * (k as f64 + 0.5) / pieces as f64);
                    // Each eye has its own outline of a cylinder, which stereo matches into
                    // one: the outline is the centre's, and seen from there.
                    let eyes = if per_view == usize::MAX {
                        vec![view.left, view.right]
                    } else {
                        vec![view.centre()]
                    };
                    if !eyes.iter().all(|eye| {
                        visible(&query, eye, &view.target, view.fov, &mid, config.tolerance)
                    }) {
                        continue;
                    }
                    // Missed in this view, it may still be seen from the next.
                    if let Some(r) = rng.as_deref_mut()
                        && r.random::<f64>() < config.dropout
                    {
                        continue;
                    }
                    seen.insert(key);
                    let mut ecvd = Ecvd {
                        position: mid,
                        direction: dir,
                    };
                    if let Some(r) = rng.as_deref_mut() {
                        ecvd.position +=
                            Vector3::from_fn(|_, _| config.position_sigma * standard_normal(r));
                        let tilt = Vector3::from_fn(|_, _| config.angle_sigma * standard_normal(r));
                        ecvd.direction = (dir + tilt - dir * dir.dot(&tilt)).normalize();
                    }
                    out.push(Sensed { ecvd, source });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_counts_stay_bounded_for_any_configuration() {
        assert_eq!(pieces(0.1, 0.01), 10);
        assert_eq!(pieces(0.1, 0.0), 100);
        assert_eq!(pieces(0.1, -1.0), 100);
        assert_eq!(pieces(0.1, f64::NAN), 10);
        assert_eq!(pieces(f64::INFINITY, 0.01), 100_000);
        assert_eq!(pieces(f64::NAN, 0.01), 1);
        assert_eq!(pieces(0.0, 0.01), 1);
    }
    use crate::hand::Hand;
    use crate::object::{Geometry, Object};
    use prehend_protocol::grasp::{HandKind, ObjectFamily};
    use rand::SeedableRng;

    fn scene_with(geometry: Geometry, family: ObjectFamily) -> Scene {
        let object = Object::standing(family, geometry, 0.1);
        // The hand well out of the way (behind and above the object, out of every view here).
        let palm = Isometry3::translation(-1.5, 0.0, 1.5);
        Scene::new(Hand::builtin(HandKind::Barrett).unwrap(), &object, &palm).unwrap()
    }

    fn block() -> Scene {
        scene_with(
            Geometry::Box {
                half: [0.03, 0.02, 0.04],
            },
            ObjectFamily::RectPrism,
        )
    }

    fn front_view() -> StereoView {
        StereoView::new(
            Vector3::new(0.5, 0.0, 0.5),
            Vector3::new(0.0, 0.0, 0.04),
            0.09,
            1.0,
        )
    }

    fn object_ecvds(scene: &Scene, views: &[StereoView]) -> Vec<Ecvd> {
        sense(
            scene,
            &[scene.object_collider],
            views,
            &EcvdConfig::EXACT,
            None,
        )
        .into_iter()
        .map(|s| s.ecvd)
        .collect()
    }

    /// Whether `e` lies on the block's edge where the coordinates fixed by `at` hold.
    fn on_edge(e: &Ecvd, at: &[(usize, f64)]) -> bool {
        at.iter().all(|(k, v)| (e.position[*k] - v).abs() < 1e-5)
    }

    #[test]
    fn a_block_shows_its_near_edges_and_hides_its_far_ones() {
        let scene = block();
        let seen = object_ecvds(&scene, &[front_view()]);
        assert!(!seen.is_empty());
        // Every descriptor lies on one of the twelve edges, along it.
        for e in &seen {
            let p = e.position;
            let fixed = [
                ((p.x.abs() - 0.03).abs() < 1e-5) as usize,
                ((p.y.abs() - 0.02).abs() < 1e-5) as usize,
                ((p.z - 0.04).abs() - 0.04).abs().lt(&1e-5) as usize,
            ];
            assert_eq!(fixed.iter().sum::<usize>(), 2, "{p:?} is on no edge");
            let free = fixed.iter().position(|f| *f == 0).unwrap();
            assert!((e.direction[free].abs() - 1.0).abs() < 1e-9);
        }
        // The top face's four edges and the near face's top edge are seen whole (1 cm
        // segments: 6 along x, 4 along y).
        let count = |at: &[(usize, f64)]| seen.iter().filter(|e| on_edge(e, at)).count();
        assert_eq!(count(&[(0, 0.03), (2, 0.08)]), 4);
        assert_eq!(count(&[(0, -0.03), (2, 0.08)]), 4);
        assert_eq!(count(&[(1, 0.02), (2, 0.08)]), 6);
        assert_eq!(count(&[(1, -0.02), (2, 0.08)]), 6);
        // The far bottom edge is behind the block.
        assert_eq!(count(&[(0, -0.03), (2, 0.0)]), 0);
    }

    #[test]
    fn what_stands_between_camera_and_object_hides_it() {
        let mut scene = block();
        let before = object_ecvds(&scene, &[front_view()]).len();
        scene.insert_clutter_item(0.2, 0.0, 0.0, 0.15, 0.3, false);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        scene.add_clutter(&mut rng, 0, 0.2, 0.3, 0.03..0.08); // registers the new body with the queries
        assert!(before > 0);
        assert_eq!(object_ecvds(&scene, &[front_view()]).len(), 0);
        // The occluder's own edges are seen instead.
        let wall = sense(
            &scene,
            &scene.clutter,
            &[front_view()],
            &EcvdConfig::EXACT,
            None,
        );
        assert!(!wall.is_empty());
        // Seen alone (as a model), the object shows all it showed before the wall stood there.
        let alone = sense_alone(
            &scene,
            &[scene.object_collider],
            &[front_view()],
            &EcvdConfig::EXACT,
            None,
        );
        assert_eq!(alone.len(), before);
        // Out of the field of view, nothing is seen.
        let mut away = front_view();
        away.target = Vector3::new(0.5, 3.0, 0.5);
        let scene = block();
        assert_eq!(object_ecvds(&scene, &[away]).len(), 0);
    }

    #[test]
    fn a_cylinder_shows_rims_and_the_outline_seen_from_the_eye() {
        let scene = scene_with(
            Geometry::Cylinder {
                radius: 0.03,
                height: 0.1,
            },
            ObjectFamily::Cylinder,
        );
        let view = StereoView::new(
            Vector3::new(0.5, 0.1, 0.3),
            Vector3::new(0.0, 0.0, 0.05),
            0.09,
            1.0,
        );
        let seen = object_ecvds(&scene, &[view]);
        let (outline, rims): (Vec<&Ecvd>, Vec<&Ecvd>) =
            seen.iter().partition(|e| e.direction.z.abs() > 0.999);
        assert!(rims.len() >= 12, "{} rim segments", rims.len());
        assert!(!outline.is_empty());
        for e in &rims {
            // Chord midpoints of a 24-gon: r cos(π/24) from the axis, at a rim's height.
            let d = e.position.xy().norm();
            assert!((d - 0.03 * (std::f64::consts::PI / 24.0).cos()).abs() < 1e-5);
            assert!(e.position.z.abs() < 1e-5 || (e.position.z - 0.1).abs() < 1e-5);
        }
        let eye = 0.5 * (view.left + view.right);
        for e in &outline {
            // On the side, where the line of sight grazes it: the radius is across the ray.
            let radial = Vector3::new(e.position.x, e.position.y, 0.0);
            assert!((radial.norm() - 0.03).abs() < 1e-5);
            let sight = Vector3::new(e.position.x - eye.x, e.position.y - eye.y, 0.0);
            assert!(radial.normalize().dot(&sight.normalize()).abs() < 1e-6);
        }
    }

    #[test]
    fn views_accumulate_and_noise_is_seeded_and_of_the_stated_size() {
        let scene = block();
        let front = front_view();
        let back = StereoView::new(
            Vector3::new(-0.5, 0.1, 0.5),
            Vector3::new(0.0, 0.0, 0.04),
            0.09,
            1.0,
        );
        let one = object_ecvds(&scene, &[front]);
        let both = object_ecvds(&scene, &[front, back]);
        assert!(both.len() > one.len());
        for (i, a) in both.iter().enumerate() {
            for b in &both[i + 1..] {
                assert!((a.position - b.position).norm() > 1e-6, "a segment twice");
            }
        }
        let config = EcvdConfig::default();
        let noisy = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            sense(
                &scene,
                &[scene.object_collider],
                &[front, back],
                &config,
                Some(&mut rng),
            )
        };
        assert_eq!(noisy(3), noisy(3));
        assert_ne!(noisy(3), noisy(4));
        let got = noisy(3);
        // Dropout 5%: most are kept.
        assert!(got.len() < both.len() && got.len() as f64 > 0.85 * both.len() as f64);
        // Every kept one is within a few σ of an exact one, with unit direction; the spread
        // per axis is about σ.
        let mut sq = 0.0;
        for s in &got {
            let nearest = both
                .iter()
                .map(|e| (e.position - s.ecvd.position).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(nearest < 6.0 * config.position_sigma * 3f64.sqrt());
            assert!((s.ecvd.direction.norm() - 1.0).abs() < 1e-12);
            sq += nearest * nearest;
        }
        let rms_per_axis = (sq / got.len() as f64 / 3.0).sqrt();
        assert!(
            (0.5 * config.position_sigma..1.2 * config.position_sigma).contains(&rms_per_axis),
            "{rms_per_axis}"
        );
    }
}
