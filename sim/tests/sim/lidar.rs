//! LiDAR ray casts against analytic answers, and the angular culling against a brute-force scan.

use std::f64::consts::{FRAC_PI_4, TAU};

use acrnav_sim::lidar::Lidar;
use acrnav_sim::{EnvConfig, LidarConfig, NavEnv, Real, Scenario, Shape};
use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{arena_toml, assert_close, builtin, pose, scenario};

const RANGE_MAX: f64 = 3.5;

/// World angle of beam `i` of 360 for heading `yaw`.
fn beam(i: usize, yaw: f64) -> f64 {
    yaw + i as f64 * TAU / 360.0
}

fn probe(scn: &Scenario, x: Real, y: Real, yaw: Real, time: Real) -> Vec<Real> {
    let ranges = NavEnv::probe(scn, &EnvConfig::default(), pose(x, y, yaw), time);
    assert_eq!(ranges.len(), 360, "probe returns one range per beam");
    ranges
}

/// Distance along the ray `o + t (cos a, sin a)` to a disk, if it hits.
fn ray_circle(o: (f64, f64), a: f64, c: (f64, f64), r: f64) -> Option<f64> {
    let (dx, dy) = (c.0 - o.0, c.1 - o.1);
    let along = dx * a.cos() + dy * a.sin();
    let across2 = dx * dx + dy * dy - along * along;
    let disc = r * r - across2;
    (disc >= 0.0 && along > 0.0).then(|| along - disc.sqrt())
}

/// Distance along the ray to a rectangle (centre, half extents, rotation), if it hits: slab method.
fn ray_box(o: (f64, f64), a: f64, c: (f64, f64), half: (f64, f64), angle: f64) -> Option<f64> {
    let (s, k) = angle.sin_cos();
    let (px, py) = (o.0 - c.0, o.1 - c.1);
    let lo = (k * px + s * py, -s * px + k * py);
    let (da, db) = (a.cos(), a.sin());
    let ld = (k * da + s * db, -s * da + k * db);
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for (p, d, h) in [(lo.0, ld.0, half.0), (lo.1, ld.1, half.1)] {
        if d.abs() < 1e-15 {
            if p.abs() > h {
                return None;
            }
            continue;
        }
        let (u, v) = ((-h - p) / d, (h - p) / d);
        t0 = t0.max(u.min(v));
        t1 = t1.min(u.max(v));
    }
    (t0 <= t1).then_some(t0)
}

/// Distance along the ray from inside the arena to its boundary.
fn ray_arena(o: (f64, f64), a: f64, hw: f64, hh: f64) -> f64 {
    let (c, s) = (a.cos(), a.sin());
    let tx = if c > 1e-12 {
        (hw - o.0) / c
    } else if c < -1e-12 {
        (-hw - o.0) / c
    } else {
        f64::INFINITY
    };
    let ty = if s > 1e-12 {
        (hh - o.1) / s
    } else if s < -1e-12 {
        (-hh - o.1) / s
    } else {
        f64::INFINITY
    };
    tx.min(ty)
}

fn clamp_range(t: f64) -> f64 {
    t.clamp(0.12, RANGE_MAX)
}

#[test]
fn lidar_circle_matches_analytic_chord() {
    // Walls 4 m away: beyond range_max, so a miss reads 3.5.
    let extra = r#"
[[static]]
shape = "circle"
center = [2.0, 0.0]
radius = 0.5
"#;
    let scn = scenario(&arena_toml(8.0, 8.0, (0.0, 0.0), 0.0, (-3.0, -3.0), extra));
    let r = probe(&scn, 0.0, 0.0, 0.0, 0.0);
    assert_close(
        r[0],
        1.5,
        1e-5,
        "beam 0 through the centre: distance 2 - radius 0.5",
    );
    // Beams 1..=14 degrees pass 2 sin(theta) < 0.5 from the centre: chord entry at
    // 2 cos(theta) - sqrt(0.25 - 4 sin^2(theta)); symmetric on the clockwise side.
    for i in 1..=14 {
        let th = beam(i, 0.0);
        let expected = 2.0 * th.cos() - (0.25 - 4.0 * th.sin().powi(2)).sqrt();
        assert_close(r[i], expected, 1e-4, format!("beam {i} into the circle"));
        assert_close(
            r[360 - i],
            expected,
            1e-4,
            format!("beam {} into the circle", 360 - i),
        );
    }
    // Beam 15 passes 2 sin(15 deg) = 0.518 > 0.5 from the centre: a miss.
    assert_eq!(r[15], 3.5, "beam 15 passes beside the circle");
    assert_eq!(r[345], 3.5, "beam 345 passes beside the circle");
    assert_eq!(r[180], 3.5, "beam 180 looks away from the circle");

    // Tangent-ish: beam 0 passing 0.49 m from the centre hits, 0.51 m misses.
    let yaw_hit = (0.49f64 / 2.0).asin();
    let r = probe(&scn, 0.0, 0.0, yaw_hit as Real, 0.0);
    let expected = 2.0 * yaw_hit.cos() - (0.25f64 - 0.49 * 0.49).sqrt();
    assert_close(
        r[0],
        expected,
        2e-4,
        "beam 0 passing 0.49 m from the centre of a 0.5 m circle",
    );
    let r = probe(&scn, 0.0, 0.0, (0.51f64 / 2.0).asin() as Real, 0.0);
    assert_eq!(
        r[0], 3.5,
        "beam 0 passing 0.51 m from the centre of a 0.5 m circle must miss"
    );

    // From another pose, aimed at the centre.
    let (x, y) = (-1.0f64, 1.0f64);
    let yaw = (0.0 - y).atan2(2.0 - x);
    let r = probe(&scn, x as Real, y as Real, yaw as Real, 0.0);
    let expected = (2.0 - x).hypot(y) - 0.5;
    assert_close(
        r[0],
        expected,
        1e-4,
        "beam 0 from (-1, 1) aimed at the centre",
    );
    // Every beam from that pose: the circle where the line-circle solution says so, else range_max.
    let mut hits = 0;
    for (i, &got) in r.iter().enumerate() {
        let a = beam(i, yaw);
        let t = ray_circle((x, y), a, (2.0, 0.0), 0.5);
        hits += usize::from(t.is_some());
        let expected = clamp_range(
            t.unwrap_or(f64::INFINITY)
                .min(ray_arena((x, y), a, 4.0, 4.0)),
        );
        assert_close(
            got,
            expected,
            1e-4,
            format!("beam {i} from (-1, 1, yaw {yaw})"),
        );
    }
    // The circle subtends 2 asin(0.5 / sqrt 10) = 18.2 degrees: 18 or 19 beams.
    assert!(
        (18..=19).contains(&hits),
        "beams hitting the circle: {hits}"
    );
}

#[test]
fn lidar_boxes_match_analytic_faces() {
    let d = FRAC_PI_4;
    let extra = format!(
        r#"
[[static]]
shape = "box"
center = [0.0, 1.5]
size = [1.0, 0.4]

[[static]]
shape = "box"
center = [2.0, 0.0]
size = [0.4, 0.4]
angle = {d:?}

[[static]]
shape = "box"
center = [-2.0, 0.3]
size = [0.6, 0.3]
angle = 0.3
"#
    );
    let scn = scenario(&arena_toml(
        8.0,
        8.0,
        (0.0, -1.0),
        0.0,
        (-3.0, -3.0),
        &extra,
    ));
    let r = probe(&scn, 0.0, 0.0, 0.0, 0.0);

    // Axis-aligned box: bottom face y = 1.3 for x in [-0.5, 0.5], i.e. beams 69..=111 degrees.
    assert_close(
        r[90],
        1.3,
        1e-5,
        "beam 90 onto the bottom face of the axis-aligned box",
    );
    for (i, &got) in r.iter().enumerate().take(112).skip(69) {
        let expected = 1.3 / beam(i, 0.0).sin();
        assert_close(
            got,
            expected,
            1e-4,
            format!("beam {i} onto the axis-aligned box"),
        );
    }
    assert_eq!(
        r[68], 3.5,
        "beam 68 passes right of the box corner (0.5, 1.3) at 68.96 deg"
    );
    assert_eq!(
        r[112], 3.5,
        "beam 112 passes left of the box corner (-0.5, 1.3)"
    );

    // Box rotated by 45 degrees (a diamond): near vertex at (2 - 0.2 sqrt 2, 0); the near faces
    // lie on x -+ y = 2 - a, so a beam at theta hits at (2 - a) / (cos theta - |sin theta|), up to
    // the top vertex (2, a) at atan(a / 2) = 8.05 deg.
    let a = 0.2 * 2f64.sqrt();
    assert_close(r[0], 2.0 - a, 1e-5, "beam 0 onto the diamond's near vertex");
    for i in 1..=8 {
        let th = beam(i, 0.0);
        let expected = (2.0 - a) / (th.cos() - th.sin());
        assert_close(r[i], expected, 1e-4, format!("beam {i} onto the diamond"));
        assert_close(
            r[360 - i],
            expected,
            1e-4,
            format!("beam {} onto the diamond", 360 - i),
        );
    }
    assert_eq!(
        r[9], 3.5,
        "beam 9 passes above the diamond's top vertex at 8.05 deg"
    );
    assert_eq!(
        r[351], 3.5,
        "beam 351 passes below the diamond's bottom vertex"
    );

    // Every beam from two poses against a slab-method reference over all three boxes.
    let boxes = [
        ((0.0, 1.5), (0.5, 0.2), 0.0),
        ((2.0, 0.0), (0.2, 0.2), d),
        ((-2.0, 0.3), (0.3, 0.15), 0.3),
    ];
    let mut hits_on_rotated = 0;
    for (x, y, yaw) in [(0.0f64, 0.0f64, 0.0f64), (-0.4, -0.6, 2.1)] {
        let r = probe(&scn, x as Real, y as Real, yaw as Real, 0.0);
        for (i, &got) in r.iter().enumerate() {
            let a = beam(i, yaw);
            let mut expected = ray_arena((x, y), a, 4.0, 4.0);
            for (k, &(c, h, ang)) in boxes.iter().enumerate() {
                if let Some(t) = ray_box((x, y), a, c, h, ang) {
                    if k == 2 && t < RANGE_MAX {
                        hits_on_rotated += 1;
                    }
                    expected = expected.min(t);
                }
            }
            assert_close(
                got,
                clamp_range(expected),
                1e-4,
                format!("beam {i} from ({x}, {y}, yaw {yaw}) against the slab reference"),
            );
        }
    }
    assert!(
        hits_on_rotated >= 5,
        "the box rotated by 0.3 rad should be hit by several beams, got {hits_on_rotated}"
    );
}

#[test]
fn lidar_arena_walls_match_analytic() {
    let scn = scenario(&arena_toml(4.0, 2.0, (0.0, 0.0), 0.0, (1.5, 0.5), ""));
    let r = probe(&scn, 0.0, 0.0, 0.0, 0.0);
    assert_close(r[0], 2.0, 1e-5, "beam 0 to the wall x = 2");
    assert_close(r[90], 1.0, 1e-5, "beam 90 to the wall y = 1");
    assert_close(r[180], 2.0, 1e-5, "beam 180 to the wall x = -2");
    assert_close(r[270], 1.0, 1e-5, "beam 270 to the wall y = -1");
    assert_close(
        r[45],
        2f64.sqrt(),
        1e-5,
        "beam 45 to the wall y = 1 at x = 1",
    );
    assert_close(r[30], 2.0, 1e-5, "beam 30 to the wall y = 1 (1 / sin 30)");
    let th20 = beam(20, 0.0);
    assert_close(
        r[20],
        2.0 / th20.cos(),
        1e-5,
        "beam 20 to the wall x = 2 (2 / cos 20)",
    );
    let corner = 0.5f64.atan().to_degrees(); // 26.57 deg: beams below reach x = 2 first
    assert!(corner > 26.0 && corner < 27.0);
    assert_close(
        r[26],
        2.0 / beam(26, 0.0).cos(),
        1e-5,
        "beam 26, just below the corner",
    );
    assert_close(
        r[27],
        1.0 / beam(27, 0.0).sin(),
        1e-5,
        "beam 27, just above the corner",
    );

    // Every beam from an off-centre, rotated pose.
    let (x, y, yaw) = (0.5f64, -0.3f64, 0.7f64);
    let r = probe(&scn, x as Real, y as Real, yaw as Real, 0.0);
    for (i, &got) in r.iter().enumerate() {
        let expected = clamp_range(ray_arena((x, y), beam(i, yaw), 2.0, 1.0));
        assert_close(
            got,
            expected,
            1e-4,
            format!("beam {i} from ({x}, {y}, yaw {yaw})"),
        );
    }

    // Close to a wall the return is clamped up to range_min.
    let r = probe(&scn, 0.0, 0.95, 0.0, 0.0);
    assert_eq!(r[90], 0.12, "a wall 0.05 m away reads range_min");
    assert_close(r[270], 1.95, 1e-5, "beam 270 from (0, 0.95)");
}

#[test]
fn lidar_sees_moving_cylinder_where_it_is_at_time_t() {
    // Back and forth along y = 2 from x = -2 to x = 2 (length 4) at 0.5 m/s from phase 0:
    // x(t) = -2 + 0.5 t for t in [0, 8], then back: x(t) = 2 - 0.5 (t - 8) for t in [8, 16].
    let extra = r#"
[[dynamic]]
radius = 0.2
speed = 0.5
motion = "back_and_forth"
waypoints = [[-2.0, 2.0], [2.0, 2.0]]

[[dynamic]]
radius = 0.1
speed = 1.0
motion = "loop"
waypoints = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
phase = 0.25
"#;
    let scn = scenario(&arena_toml(6.0, 6.0, (0.0, -2.5), 0.0, (2.5, -2.5), extra));
    let x_of = |t: f64| {
        let u = (0.5 * t) % 8.0;
        if u <= 4.0 { -2.0 + u } else { 6.0 - u }
    };
    for t in [0.0f64, 3.0, 7.5, 8.0, 10.0, 13.0, 16.0, 21.0] {
        let movers = NavEnv::movers_at(&scn, t as Real);
        assert_eq!(movers.len(), 2, "one shape per moving cylinder");
        let Shape::Circle { center, radius } = movers[0] else {
            panic!("a moving cylinder is a circle, got {:?}", movers[0]);
        };
        assert_eq!(radius, 0.2, "radius of the back-and-forth cylinder");
        assert_close(
            center.x,
            x_of(t),
            1e-5,
            format!("back-and-forth x at t = {t}"),
        );
        assert_close(center.y, 2.0, 1e-6, format!("back-and-forth y at t = {t}"));
    }
    // Loop of perimeter 8 with phase 0.25: starts at (1, -1) and goes up the right side at 1 m/s.
    for (t, ex, ey) in [
        (0.0, 1.0, -1.0),
        (1.0, 1.0, 0.0),
        (2.5, 0.5, 1.0),
        (9.0, 1.0, 0.0),
    ] {
        let c = NavEnv::movers_at(&scn, t)[1].center();
        assert_close(c.x, ex, 1e-5, format!("loop x at t = {t}"));
        assert_close(c.y, ey, 1e-5, format!("loop y at t = {t}"));
    }

    // Looking straight up from (-0.5, 0): at t = 3 the cylinder is at (-0.5, 2), 1.8 m to its surface.
    let up = std::f32::consts::FRAC_PI_2;
    let r = probe(&scn, -0.5, 0.0, up, 3.0);
    assert_close(r[0], 1.8, 1e-4, "beam toward the cylinder at t = 3");
    // At t = 10 it has turned back and is at (1, 2): the same beam reaches the wall y = 3.
    let r = probe(&scn, -0.5, 0.0, up, 10.0);
    assert_close(r[0], 3.0, 1e-4, "beam where the cylinder was, at t = 10");
    // ... and a beam aimed at (1, 2) from (0.5, 0) hits it at sqrt(4.25) - 0.2.
    let yaw = 2f64.atan2(0.5);
    let r = probe(&scn, 0.5, 0.0, yaw as Real, 10.0);
    assert_close(
        r[0],
        4.25f64.sqrt() - 0.2,
        1e-4,
        "beam toward the cylinder at t = 10",
    );
}

/// Reference scan: every beam against the arena and every shape, min, clamp. Beam directions are
/// computed exactly as the LiDAR does, so only the culling can make a difference.
fn brute_force(
    cfg: &LidarConfig,
    scn: &Scenario,
    shapes: &[Shape],
    origin: Point2<Real>,
    yaw: Real,
) -> Vec<Real> {
    let step = std::f32::consts::TAU / cfg.beams as Real;
    let (s, c) = yaw.sin_cos();
    (0..cfg.beams)
        .map(|i| {
            let (rc, rs) = ((i as Real * step).cos(), (i as Real * step).sin());
            let dir = Vector2::new(c * rc - s * rs, s * rc + c * rs);
            let mut r = scn.arena.cast(origin, dir, cfg.range_max);
            for shape in shapes {
                if let Some(t) = shape.cast(origin, dir, cfg.range_max) {
                    r = r.min(t);
                }
            }
            r.clamp(cfg.range_min, cfg.range_max)
        })
        .collect()
}

#[test]
fn lidar_culling_drops_no_hits() {
    let mut rng = ChaCha8Rng::seed_from_u64(20_240_601);
    let mut compared = 0usize;
    for name in ["env3", "train"] {
        let scn = builtin(name);
        let (hw, hh) = (scn.arena.half_width, scn.arena.half_height);
        for beams in [360usize, 97] {
            let cfg = LidarConfig {
                beams,
                sectors: 1,
                ..LidarConfig::default()
            };
            let lidar = Lidar::new(&cfg);
            let mut fast = vec![0.0; beams];
            for k in 0..1500 {
                let time = rng.random_range(0.0..60.0);
                let mut shapes = scn.statics.clone();
                shapes.extend(NavEnv::movers_at(&scn, time));
                let mut p = Point2::new(
                    rng.random_range(-hw + 0.01..hw - 0.01),
                    rng.random_range(-hh + 0.01..hh - 0.01),
                );
                // Two thirds of the poses hug a random shape's surface, where spans are widest.
                if k % 3 != 0 {
                    let shape = shapes[rng.random_range(0..shapes.len())];
                    let (d, q) = shape.nearest(p);
                    if d > 0.0 {
                        let gap = if k % 3 == 1 {
                            rng.random_range(0.0..0.3)
                        } else {
                            rng.random_range(1e-4..1e-2)
                        };
                        p = q + (p - q) / d * gap;
                    }
                }
                if !scn.arena.contains_disk(p, 0.001) {
                    continue;
                }
                let yaw = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
                lidar.scan_exact(&scn.arena, &shapes, p, yaw, &mut fast);
                let slow = brute_force(&cfg, &scn, &shapes, p, yaw);
                for (i, (&f, &s)) in fast.iter().zip(&slow).enumerate() {
                    assert!(
                        (f - s).abs() <= 1e-5,
                        "{name}, {beams} beams: culled scan differs from brute force at beam {i}: \
                         {f} vs {s}; pose ({}, {}, yaw {yaw}), mover time {time}",
                        p.x,
                        p.y
                    );
                }
                compared += 1;
            }
        }
    }
    assert!(compared > 5000, "too few poses compared: {compared}");
}
