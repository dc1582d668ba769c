//! The CDR decoder is input from strangers: random bytes, random truncations and random byte
//! flips of real messages give a typed error or a message, never a panic; random messages
//! written and read back come back equal.

use pbvs_core::PinholeIntrinsics;
use pbvs_core::{
    LedPoint, Pose, Timestamp, Twist,
    nalgebra::{Point2, Translation3, UnitQuaternion, Vector3},
};
use pbvs_datasets::CameraCalibration;
use pbvs_datasets::ros2::{CdrError, Decoder, Definitions, encode, types};
use proptest::prelude::*;

/// One valid payload of every type pbvs reads.
fn samples() -> Vec<(&'static str, Vec<u8>)> {
    let t = Timestamp(1_700_000_000_123_456_789);
    let points = vec![
        LedPoint { id: Some(0), uv: Point2::new(300.5, 200.25) },
        LedPoint { id: None, uv: Point2::new(410.0, 333.0) },
    ];
    let pose =
        Pose::from_parts(Translation3::new(0.1, -0.2, 0.7), UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3));
    let estimate = pbvs_datasets::schema::PoseEstimate {
        timestamp: pbvs_datasets::schema::Time { sec: 1, nsec: 2 },
        estimator: "lm".into(),
        c_from_o: None,
        covariance: Some(vec![1e-6; 36]),
        reprojection_rms_px: Some(0.3),
        iterations: Some(4),
        error: None,
    };
    vec![
        (
            "sensor_msgs/msg/CameraInfo",
            encode::camera_info(t, &CameraCalibration::pinhole(&PinholeIntrinsics::default(), "cam")),
        ),
        ("vision_msgs/msg/Detection2DArray", encode::detections(t, "cam", &points, 8.0)),
        ("pbvs_msgs/msg/LedObservation", encode::led_observation(t, "cam", &points)),
        ("pbvs_msgs/msg/LedTarget", encode::led_target(t, "object", &pbvs_core::LedTarget::default())),
        (
            "geometry_msgs/msg/TwistStamped",
            encode::twist_stamped(t, "cam", &Twist::new(Vector3::x(), Vector3::z())),
        ),
        ("geometry_msgs/msg/PoseStamped", encode::pose_stamped(t, "cam", &pose)),
        ("tf2_msgs/msg/TFMessage", encode::tf_message(t, "cam", "object", &pose)),
        ("pbvs_msgs/msg/PoseEstimate", encode::pose_estimate(t, &estimate, Some(&pose))),
        ("pbvs_msgs/msg/State", encode::state(t, &Vector3::x(), &Vector3::y())),
        (
            "sensor_msgs/msg/Image",
            encode::image(t, "cam", 2, 2, "mono16", true, 4, &[0, 1, 0, 2, 0, 3, 0, 4]),
        ),
        (
            "sensor_msgs/msg/CompressedImage",
            encode::compressed_image(t, "cam", "mono8; png compressed", &[137, 80, 78, 71, 13, 10, 26, 10]),
        ),
    ]
}

#[test]
fn the_samples_cover_every_type_pbvs_reads_and_all_read() {
    let s = samples();
    assert_eq!(s.len(), types::READ.len());
    for (name, payload) in &s {
        assert!(types::READ.contains(name));
        types::read_message(name, &types::schema_text(name), payload, true)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn every_strict_prefix_of_every_message_is_refused() {
    for (name, payload) in samples() {
        let defs = Definitions::parse(name, &types::schema_text(name)).unwrap();
        let mut decoder = Decoder::new();
        for n in 0..payload.len() {
            assert!(decoder.decode(&defs, &payload[..n]).is_err(), "{name}: a prefix of {n} bytes decoded");
            for first in [true, false] {
                let r = types::read_message(name, &types::schema_text(name), &payload[..n], first);
                assert!(r.is_err(), "{name}: a prefix of {n} bytes read as {r:?}");
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic(pick in 0usize..9, bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let name = types::READ[pick];
        let text = types::schema_text(name);
        let _ = types::read_message(name, &text, &bytes, true);
        // With a valid header, the body is what is random.
        let mut framed = vec![0, 1, 0, 0];
        framed.extend_from_slice(&bytes);
        let _ = types::read_message(name, &text, &framed, false);
    }

    #[test]
    fn byte_flips_of_real_messages_never_panic_and_read_alike_whole_and_reduced(
        pick in 0usize..9,
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
    ) {
        let (name, mut payload) = samples().swap_remove(pick);
        for (i, b) in flips {
            let k = i.index(payload.len());
            payload[k] = b;
        }
        let text = types::schema_text(name);
        let whole = types::read_message(name, &text, &payload, true);
        let reduced = types::read_message(name, &text, &payload, false);
        if let (Ok((a, _)), Ok((b, _))) = (&whole, &reduced) {
            prop_assert_eq!(a, b);
        }
        prop_assert!(whole.is_err() || reduced.is_ok(), "the reduced decode refuses what the whole one reads");
    }

    /// No sequence count is trusted: a count the payload cannot hold is refused before anything
    /// is allocated for it, whatever the count.
    #[test]
    fn huge_counts_are_refused_by_length(count in 5u32.., tail in proptest::collection::vec(any::<u8>(), 0..64)) {
        let defs = Definitions::parse("pbvs_msgs/msg/LedObservation", &types::schema_text("pbvs_msgs/msg/LedObservation")).unwrap();
        let mut w = pbvs_datasets::ros2::CdrWriter::new();
        w.i32(1);
        w.u32(2);
        w.string("cam");
        w.u32(count);
        let mut payload = w.finish();
        payload.extend_from_slice(&tail);
        let e = Decoder::new().decode(&defs, &payload).unwrap_err();
        let is_length = matches!(e, CdrError::Length { .. });
        prop_assert!(is_length, "{e}");
    }

    #[test]
    fn led_points_written_and_read_come_back_equal(
        points in proptest::collection::vec((proptest::option::of(0u32..1000), -1e4..1e4f64, -1e4..1e4f64), 0..40),
        sec in 0u64..2_000_000_000, nsec in 0u64..1_000_000_000, big_endian in any::<bool>(),
    ) {
        let points: Vec<LedPoint> = points.into_iter().map(|(id, u, v)| LedPoint { id, uv: Point2::new(u, v) }).collect();
        let t = Timestamp(sec * 1_000_000_000 + nsec);
        let payload = if big_endian {
            let mut w = pbvs_datasets::ros2::CdrWriter::big_endian();
            w.i32(sec as i32);
            w.u32(nsec as u32);
            w.string("cam");
            w.sequence_len(points.len());
            for p in &points {
                w.i32(p.id.map_or(-1, |i| i as i32));
                w.f64(p.uv.x);
                w.f64(p.uv.y);
            }
            w.finish()
        } else {
            encode::led_observation(t, "cam", &points)
        };
        for name in ["pbvs_msgs/msg/LedObservation", "vision_msgs/msg/Detection2DArray"] {
            let payload = if name.starts_with("vision") { encode::detections(t, "cam", &points, 5.0) } else { payload.clone() };
            let (got, frame) = types::read_message(name, &types::schema_text(name), &payload, true).unwrap();
            prop_assert_eq!(frame.as_deref(), Some("cam"));
            let stamp = if t.0 == 0 { "None".to_owned() } else { format!("Some({})", t.0) };
            let points_debug = format!("{points:?}");
            let debug = format!("at {stamp}: Leds {{ points: {points_debug}, unreadable_ids: 0 }}");
            prop_assert!(got.ends_with(&debug), "{} vs {}", got, debug);
        }
    }
}
