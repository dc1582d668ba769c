//! ROS 2 bags in and out, and logs that are not tidy: every rule of `docs/log-format.md`'s
//! reading section, each with a log built here message by message.

use std::collections::BTreeMap;
use std::io::Cursor;

use pbvs_core::{
    LedPoint, LedTarget, Observation, PbvsState, PinholeIntrinsics, Pose, PoseEstimate, Situation, Timestamp,
    Twist,
    nalgebra::{Point2, Translation3, UnitQuaternion, Vector3},
};
use pbvs_datasets::ros2::{CdrWriter, encode, types};
use pbvs_datasets::{
    CameraCalibration, DatasetError, Episode, EpisodeWriter, LogFormat, ReadWarning, Role, TopicMap,
    TwistAction, read_episode, read_episode_with, schema, topics,
};

const MS: u64 = 1_000_000;

fn pose(k: u64) -> Pose {
    Situation::new(0.01 * k as f64, -0.02, 0.5 + 0.002 * k as f64, 5.0, -3.0, 0.7 * k as f64).to_pose()
}

fn points(c_from_o: &Pose, labelled: bool) -> Vec<LedPoint> {
    let k = PinholeIntrinsics::default();
    LedTarget::default()
        .points_in_object()
        .iter()
        .enumerate()
        .map(|(id, p)| LedPoint {
            id: labelled.then_some(id as u32),
            uv: k.project(&(c_from_o * p)).unwrap(),
        })
        .collect()
}

/// A run as `pbvs run --record` writes one, in `format`.
fn run_log(format: LogFormat, frames: u64) -> Vec<u8> {
    let mut cursor = Cursor::new(Vec::new());
    let mut w = EpisodeWriter::options().format(format).flush_every(7).create(&mut cursor).unwrap();
    w.write_metadata("pbvs", BTreeMap::from([("seed".to_owned(), "7".to_owned())])).unwrap();
    w.write_calibration(&PinholeIntrinsics::default(), Timestamp(0)).unwrap();
    w.write_target(&LedTarget::default(), Timestamp(0)).unwrap();
    for k in 0..frames {
        let stamp = Timestamp(k * 80 * MS);
        let truth = pose(k);
        let obs =
            Observation { stamp, points: points(&truth, k % 3 != 0), ground_truth_c_from_o: Some(truth) };
        w.write_observation(&obs).unwrap();
        if k % 5 == 4 {
            let err = pbvs_core::EstimateError::TooFewPoints { required: 4, actual: 2 };
            w.write_estimate(stamp, "posit", None, Some(&err)).unwrap();
        } else {
            let mut est = PoseEstimate::from_pose(stamp, truth);
            est.covariance = Some(pbvs_core::nalgebra::Matrix6::from_fn(|i, j| (i * 6 + j) as f64 * 1e-6));
            est.reprojection_rms_px = 0.25;
            est.iterations = 3;
            w.write_estimate(stamp, "posit", Some(&est), None).unwrap();
        }
        w.write_twist(
            stamp,
            &Twist::new(Vector3::new(0.1, -0.05 * k as f64, 0.2), Vector3::new(0.01, 0.0, -0.03)),
        )
        .unwrap();
        let state = PbvsState::from_poses(&Pose::identity(), &truth);
        w.write_state(stamp, &state, false).unwrap();
        w.write_state(stamp, &state, true).unwrap();
    }
    w.finish().unwrap();
    cursor.into_inner()
}

/// Every message of a log: `(topic, log_time, payload)`, by topic in file order.
fn messages(bytes: &[u8]) -> BTreeMap<String, Vec<(u64, Vec<u8>)>> {
    let mut out: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        out.entry(m.channel.topic.clone()).or_default().push((m.log_time, m.data.into_owned()));
    }
    out
}

fn convert(bytes: &[u8], format: LogFormat) -> Vec<u8> {
    let episode = read_episode(bytes).unwrap();
    let mut cursor = Cursor::new(Vec::new());
    let mut w = EpisodeWriter::options().format(format).create(&mut cursor).unwrap();
    w.write_episode(&episode).unwrap();
    w.finish().unwrap();
    cursor.into_inner()
}

#[test]
fn json_to_ros2_to_json_gives_back_the_same_messages() {
    let json = run_log(LogFormat::Json, 40);
    let ros2 = convert(&json, LogFormat::Ros2);
    let back = convert(&ros2, LogFormat::Json);
    let (a, b) = (messages(&json), messages(&back));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (topic, list) in &a {
        assert_eq!(list.len(), b[topic].len(), "{topic}");
        for (i, (m, n)) in list.iter().zip(&b[topic]).enumerate() {
            assert_eq!(m, n, "{topic} message {i} differs");
        }
    }
    // And the episodes read from the JSON log and the ROS 2 bag are the same.
    let (ej, er) = (read_episode(&json).unwrap(), read_episode(&ros2).unwrap());
    assert_eq!(ej.observations, er.observations);
    assert_eq!(ej.twists, er.twists);
    assert_eq!(ej.estimates, er.estimates);
    assert_eq!(ej.true_states, er.true_states);
    assert_eq!(ej.estimated_states, er.estimated_states);
    assert_eq!((ej.intrinsics, &ej.target), (er.intrinsics, &er.target));
    assert_eq!(ej.metadata, er.metadata);
    assert!(er.warnings.is_empty(), "{:?}", er.warnings);
    assert_eq!(er.topic_of(Role::Leds), Some(topics::LEDS));
    assert_eq!(er.topic_of(Role::Calibration), Some(topics::CAMERA_INFO));
    assert_eq!(er.topic_of(Role::Truth), Some(topics::TRUTH));
}

#[test]
fn a_pbvs_bag_is_a_ros2_bag() {
    let bytes = run_log(LogFormat::Ros2, 5);
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let header = mcap::read::LinearReader::new(&bytes)
        .unwrap()
        .find_map(|r| match r.unwrap() {
            mcap::records::Record::Header(h) => Some(h),
            _ => None,
        })
        .unwrap();
    assert_eq!(header.profile, "ros2");
    // Every topic but the camera image, which a run of the point sensor has none of.
    assert_eq!(summary.channels.len(), topics::ROS2.len() - 1);
    assert!(summary.channels.values().all(|c| c.topic != topics::IMAGE_COMPRESSED));
    for ch in summary.channels.values() {
        let (_, ty) = topics::ROS2.iter().find(|(t, _)| *t == ch.topic).expect("a pbvs ROS 2 topic");
        assert_eq!(ch.message_encoding, "cdr");
        let schema = ch.schema.as_ref().unwrap();
        assert_eq!((schema.name.as_str(), schema.encoding.as_str()), (*ty, "ros2msg"));
        assert_eq!(std::str::from_utf8(&schema.data).unwrap(), types::schema_text(ty));
        let qos = &ch.metadata["offered_qos_profiles"];
        assert!(qos.starts_with("- history: 1\n  depth: ") && qos.contains("reliability: 1"), "{qos}");
        let latched = ch.topic == topics::CAMERA_INFO || ch.topic == topics::TARGET;
        assert!(qos.contains(if latched { "durability: 1" } else { "durability: 2" }), "{}: {qos}", ch.topic);
    }
}

/// A hand-built log: channels by `(topic, schema name, schema encoding, schema text, message
/// encoding)`, messages `(topic, log_time, bytes)` in the order given.
struct Log {
    w: mcap::Writer<Cursor<Vec<u8>>>,
    channels: BTreeMap<String, u16>,
}

impl Log {
    fn new() -> Self {
        let w = mcap::WriteOptions::new().profile("ros2").create(Cursor::new(Vec::new())).unwrap();
        Self { w, channels: BTreeMap::new() }
    }

    fn ros2(&mut self, topic: &str, ty: &str) -> &mut Self {
        let text = types::schema_text(ty);
        self.channel(topic, ty, "ros2msg", &text, "cdr")
    }

    fn json(&mut self, topic: &str, schema_name: &str) -> &mut Self {
        let text = schema::json_schema(schema_name).unwrap();
        self.channel(topic, schema_name, "jsonschema", &text, "json")
    }

    fn channel(&mut self, topic: &str, name: &str, enc: &str, text: &str, msg_enc: &str) -> &mut Self {
        let sid = self.w.add_schema(name, enc, text.as_bytes()).unwrap();
        let id = self.w.add_channel(sid, topic, msg_enc, &BTreeMap::new()).unwrap();
        self.channels.insert(topic.to_owned(), id);
        self
    }

    fn put(&mut self, topic: &str, log_time: u64, data: &[u8]) -> &mut Self {
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[topic],
            sequence: 0,
            log_time,
            publish_time: log_time,
        };
        self.w.write_to_known_channel(&header, data).unwrap();
        self
    }

    fn bytes(&mut self) -> Vec<u8> {
        self.w.finish().unwrap();
        let w = std::mem::replace(
            &mut self.w,
            mcap::WriteOptions::new().create(Cursor::new(Vec::new())).unwrap(),
        );
        w.into_inner().into_inner()
    }
}

fn leds_json(stamp_ns: u64, points: &[LedPoint]) -> Vec<u8> {
    let m = schema::LedObservation {
        timestamp: schema::Time::from_nanos(stamp_ns).unwrap(),
        frame_id: "camera".into(),
        points: points.iter().map(|p| schema::LedPoint { id: p.id, u: p.uv.x, v: p.uv.y }).collect(),
    };
    serde_json::to_vec(&m).unwrap()
}

fn warning<'a>(e: &'a Episode, kind: &str) -> &'a ReadWarning {
    e.warnings
        .iter()
        .find(|w| w.kind() == kind)
        .unwrap_or_else(|| panic!("no {kind} warning in {:?}", e.warnings))
}

#[test]
fn messages_out_of_time_order_are_read_in_time_order() {
    let mut log = Log::new();
    log.json(topics::LEDS, "pbvs.LedObservation");
    let order = [3u64, 0, 1, 5, 2, 4, 7, 6];
    for &k in &order {
        log.put(topics::LEDS, k * 80 * MS, &leds_json(k * 80 * MS, &points(&pose(k), true)));
    }
    let e = read_episode(&log.bytes()).unwrap();
    let stamps: Vec<u64> = e.observations.iter().map(|o| o.stamp.0).collect();
    assert_eq!(stamps, (0..8).map(|k| k * 80 * MS).collect::<Vec<_>>());
    assert_eq!(e.observations[5].points, points(&pose(5), true));
    assert!(matches!(warning(&e, "out_of_order"), ReadWarning::OutOfOrder { count: 5, .. }));
}

#[test]
fn a_repeated_stamp_keeps_one_frame_and_is_counted() {
    let mut log = Log::new();
    log.json(topics::LEDS, "pbvs.LedObservation");
    for k in 0..6u64 {
        let m = leds_json(k * 80 * MS, &points(&pose(k), true));
        log.put(topics::LEDS, k * 80 * MS, &m);
        if k == 2 {
            log.put(topics::LEDS, k * 80 * MS, &m); // the same image twice
            log.put(topics::LEDS, k * 80 * MS, &leds_json(k * 80 * MS, &points(&pose(9), true)));
        }
    }
    let e = read_episode(&log.bytes()).unwrap();
    assert_eq!(e.observations.len(), 6);
    assert_eq!(e.observations[2].points, points(&pose(2), true), "the first of the stamp is kept");
    assert!(matches!(
        warning(&e, "duplicate_stamps"),
        ReadWarning::DuplicateStamps { count: 2, differing: 1, .. }
    ));
}

#[test]
fn what_the_schema_promises_is_checked() {
    // nsec = 2e9 breaks the schema: the message is skipped, named by topic, index and reason.
    let mut log = Log::new();
    log.json(topics::LEDS, "pbvs.LedObservation");
    log.put(topics::LEDS, 0, &leds_json(0, &points(&pose(0), true)));
    log.put(
        topics::LEDS,
        80 * MS,
        br#"{"timestamp":{"sec":0,"nsec":2000000000},"frame_id":"camera","points":[]}"#,
    );
    let e = read_episode(&log.bytes()).unwrap();
    assert_eq!(e.observations.len(), 1);
    match warning(&e, "skipped") {
        ReadWarning::Skipped { topic, count: 1, of: 2, index: 1, message } => {
            assert_eq!(topic, topics::LEDS);
            assert!(message.contains("nsec"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    // A timestamp 1 s from its log_time: log_time is the frame time, and the reader says so.
    let mut log = Log::new();
    log.json(topics::LEDS, "pbvs.LedObservation");
    for k in 0..4u64 {
        let t = k * 80 * MS;
        log.put(topics::LEDS, t, &leds_json(if k == 1 { t + 1000 * MS } else { t }, &points(&pose(k), true)));
    }
    let e = read_episode(&log.bytes()).unwrap();
    assert_eq!(e.observations[1].stamp, Timestamp(80 * MS));
    assert!(matches!(
        warning(&e, "stamp_mismatch"),
        ReadWarning::StampMismatch { count: 1, max_ns: 1_000_000_000, .. }
    ));
    // A calibration after frame 10 applies to every frame, and the reader says how many came
    // before it.
    let mut log = Log::new();
    log.json(topics::LEDS, "pbvs.LedObservation").json(topics::CALIBRATION, "foxglove.CameraCalibration");
    for k in 0..20u64 {
        let t = k * 80 * MS;
        log.put(topics::LEDS, t, &leds_json(t, &points(&pose(k), true)));
        if k == 10 {
            let c = serde_json::json!({"timestamp": {"sec": 0, "nsec": t}, "frame_id": "camera", "width": 768,
                "height": 576, "distortion_model": "plumb_bob", "D": [], "K": [800.0, 0.0, 384.0, 0.0, 800.0, 288.0, 0.0, 0.0, 1.0],
                "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "P": [800.0, 0.0, 384.0, 0.0, 0.0, 800.0, 288.0, 0.0, 0.0, 0.0, 1.0, 0.0]});
            log.put(topics::CALIBRATION, t, &serde_json::to_vec(&c).unwrap());
        }
    }
    let e = read_episode(&log.bytes()).unwrap();
    assert_eq!(e.intrinsics, Some(PinholeIntrinsics::default()));
    assert!(matches!(warning(&e, "calibration_late"), ReadWarning::CalibrationLate { frames_before: 10 }));
}

fn led_observation_be(stamp_ns: u64, points: &[LedPoint]) -> Vec<u8> {
    let mut w = CdrWriter::big_endian();
    w.i32((stamp_ns / 1_000_000_000) as i32);
    w.u32((stamp_ns % 1_000_000_000) as u32);
    w.string("camera_optical");
    w.sequence_len(points.len());
    for p in points {
        w.i32(p.id.map_or(-1, |i| i as i32));
        w.f64(p.uv.x);
        w.f64(p.uv.y);
    }
    w.finish()
}

#[test]
fn big_endian_cdr_reads_the_same_as_little_endian() {
    let mut log = Log::new();
    log.ros2("/a", "pbvs_msgs/msg/LedObservation").ros2("/b", "pbvs_msgs/msg/LedObservation");
    for k in 0..5u64 {
        let t = 1_700_000_000_000_000_000 + k * 80 * MS;
        let p = points(&pose(k), k % 2 == 0);
        log.put("/a", t + 3 * MS, &led_observation_be(t, &p));
        log.put("/b", t + 3 * MS, &encode::led_observation(Timestamp(t), "camera_optical", &p));
    }
    let bytes = log.bytes();
    let a = read_episode_with(&bytes, &TopicMap { leds: Some("/a".into()), ..TopicMap::default() }).unwrap();
    let b = read_episode_with(&bytes, &TopicMap { leds: Some("/b".into()), ..TopicMap::default() }).unwrap();
    assert_eq!(a.observations.len(), 5);
    assert_eq!(a.observations, b.observations);
    // header.stamp is the frame time, not the recorder's log_time 3 ms later.
    assert_eq!(a.observations[0].stamp, Timestamp(1_700_000_000_000_000_000));
    assert_eq!(a.frames.camera, "camera_optical");
    // Two candidate topics and no mapping: neither is guessed.
    match read_episode(&bytes) {
        Err(DatasetError::Mapping { role: Role::Leds, topic, .. }) => assert_eq!(topic, "/a, /b"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_mapped_topic_that_is_absent_or_of_another_type_is_refused() {
    let mut log = Log::new();
    log.ros2("/leds", "pbvs_msgs/msg/LedObservation").ros2("/cmd", "geometry_msgs/msg/TwistStamped");
    log.put("/leds", 0, &encode::led_observation(Timestamp(0), "camera", &points(&pose(0), true)));
    let bytes = log.bytes();
    let e = read_episode_with(&bytes, &TopicMap { leds: Some("/nope".into()), ..TopicMap::default() })
        .unwrap_err();
    assert!(
        matches!(&e, DatasetError::Mapping { role: Role::Leds, .. })
            && e.to_string().contains("no such topic"),
        "{e}"
    );
    let e = read_episode_with(&bytes, &TopicMap { leds: Some("/cmd".into()), ..TopicMap::default() })
        .unwrap_err();
    assert!(e.to_string().contains("cannot feed the leds"), "{e}");
    // Unmapped, the one LED topic and the one twist topic are taken.
    let e = read_episode(&bytes).unwrap();
    assert_eq!((e.topic_of(Role::Leds), e.topic_of(Role::Twist)), (Some("/leds"), Some("/cmd")));
}

fn info(model: &str, d: &[f64]) -> CameraCalibration {
    let mut c = CameraCalibration::pinhole(&PinholeIntrinsics::default(), "camera");
    c.distortion_model = model.into();
    c.d = d.to_vec();
    c
}

#[test]
fn distorted_points_are_undistorted_and_unknown_models_refused_by_name() {
    let d = [-0.25, 0.08, 0.001, -0.0005, 0.0];
    let calibration = info("plumb_bob", &d);
    let dist = calibration.distortion().unwrap().unwrap();
    let k = PinholeIntrinsics::default();
    let mut log = Log::new();
    log.ros2("/camera/camera_info", "sensor_msgs/msg/CameraInfo")
        .ros2("/leds", "vision_msgs/msg/Detection2DArray");
    log.put("/camera/camera_info", 0, &encode::camera_info(Timestamp(0), &calibration));
    let truth: Vec<Vec<LedPoint>> = (0..5).map(|i| points(&pose(i), true)).collect();
    for (i, p) in truth.iter().enumerate() {
        // The tracker sees distorted points.
        let seen: Vec<LedPoint> = p
            .iter()
            .map(|q| {
                let (x, y) = ((q.uv.x - k.cx) / k.fx, (q.uv.y - k.cy) / k.fy);
                let (xd, yd) = dist.apply(x, y);
                LedPoint { id: q.id, uv: Point2::new(xd * k.fx + k.cx, yd * k.fy + k.cy) }
            })
            .collect();
        let t = Timestamp(i as u64 * 80 * MS);
        log.put("/leds", t.0, &encode::detections(t, "camera", &seen, 10.0));
    }
    let e = read_episode(&log.bytes()).unwrap();
    assert_eq!(e.intrinsics, Some(k));
    assert!(
        e.calibration
            .as_ref()
            .unwrap()
            .model
            .as_ref()
            .unwrap()
            .describe()
            .contains("undistorted (plumb_bob)")
    );
    for (obs, p) in e.observations.iter().zip(&truth) {
        for (a, b) in obs.points.iter().zip(p) {
            assert_eq!(a.id, b.id);
            assert!((a.uv - b.uv).norm() < 1e-6, "{} vs {}", a.uv, b.uv);
        }
    }
    // An equidistant (fisheye) model is named and refused; the points are kept as logged.
    let mut log = Log::new();
    log.ros2("/camera/camera_info", "sensor_msgs/msg/CameraInfo")
        .ros2("/leds", "vision_msgs/msg/Detection2DArray");
    log.put(
        "/camera/camera_info",
        0,
        &encode::camera_info(Timestamp(0), &info("equidistant", &[0.1, 0.0, 0.0, 0.0])),
    );
    log.put("/leds", 0, &encode::detections(Timestamp(0), "camera", &truth[0], 10.0));
    let e = read_episode(&log.bytes()).unwrap();
    assert!(e.intrinsics.is_none());
    let err = e.calibration.as_ref().unwrap().model.as_ref().unwrap_err();
    assert!(err.to_string().contains("\"equidistant\""), "{err}");
    assert_eq!(e.observations[0].points, truth[0]);
}

fn tf(stamp: u64, list: &[(&str, &str, Pose)]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.sequence_len(list.len());
    for (parent, child, p) in list {
        w.i32((stamp / 1_000_000_000) as i32);
        w.u32((stamp % 1_000_000_000) as u32);
        w.string(parent);
        w.string(child);
        let q = p.rotation.quaternion();
        for c in [p.translation.x, p.translation.y, p.translation.z, q.i, q.j, q.k, q.w] {
            w.f64(c);
        }
    }
    w.finish()
}

#[test]
fn truth_comes_from_the_transform_tree_by_frame_names() {
    // Motion capture: world → camera_rig (moving, 200 Hz, its own clock), a static
    // camera_rig → camera_optical, and a static world → target.
    let world_from_target =
        Pose::from_parts(Translation3::new(0.1, 0.2, 1.0), UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3));
    let rig_from_camera = Pose::from_parts(
        Translation3::new(0.0, 0.05, 0.02),
        UnitQuaternion::from_euler_angles(-1.5, 0.0, 0.1),
    );
    let world_from_rig = |t: u64| {
        let s = t as f64 * 1e-9;
        Pose::from_parts(
            Translation3::new(0.1 * s, 0.0, 0.05 * s),
            UnitQuaternion::from_euler_angles(0.0, 0.02 * s, 0.0),
        )
    };
    let mut log = Log::new();
    log.ros2("/leds", "pbvs_msgs/msg/LedObservation")
        .ros2("/tf", "tf2_msgs/msg/TFMessage")
        .ros2("/tf_static", "tf2_msgs/msg/TFMessage");
    log.put(
        "/tf_static",
        0,
        &tf(0, &[("camera_rig", "camera_optical", rig_from_camera), ("world", "target", world_from_target)]),
    );
    for i in 0..100u64 {
        let t = i * 5 * MS;
        log.put("/tf", t, &tf(t, &[("world", "camera_rig", world_from_rig(t))]));
    }
    for k in 0..6u64 {
        let t = k * 80 * MS + 2 * MS; // between two mocap samples
        log.put(
            "/leds",
            t,
            &encode::led_observation(Timestamp(t), "camera_optical", &points(&pose(0), true)),
        );
    }
    let bytes = log.bytes();
    // Without the object's frame name there is no truth (and no complaint: the tree has no
    // frame "object").
    let e = read_episode(&bytes).unwrap();
    assert!(!e.has_ground_truth() && e.warnings.is_empty(), "{:?}", e.warnings);
    let map = TopicMap { object_frame: Some("target".into()), ..TopicMap::default() };
    let e = read_episode_with(&bytes, &map).unwrap();
    for obs in &e.observations {
        let t = obs.stamp.0;
        let expected = (world_from_rig(t) * rig_from_camera).inverse() * world_from_target;
        let got = obs.ground_truth_c_from_o.unwrap();
        assert!((got.translation.vector - expected.translation.vector).norm() < 1e-6, "{t}");
        assert!(got.rotation.angle_to(&expected.rotation) < 1e-6);
    }
    assert!(e.frames.truth_source.as_deref().unwrap().contains("6 of 6 frames"), "{:?}", e.frames);
    // Frames named that the tree does not connect: said, not guessed.
    let map = TopicMap {
        object_frame: Some("target".into()),
        camera_frame: Some("elsewhere".into()),
        ..TopicMap::default()
    };
    let e = read_episode_with(&bytes, &map).unwrap();
    assert!(!e.has_ground_truth());
    let _ = warning(&e, "no_truth");
}

#[test]
fn twists_in_other_frames_are_brought_into_the_camera_frame() {
    let tool_from_camera =
        Pose::from_parts(Translation3::new(0.0, 0.0, 0.1), UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5));
    let base_from_tool =
        Pose::from_parts(Translation3::new(0.5, 0.0, 0.4), UnitQuaternion::from_euler_angles(3.1, 0.0, 0.0));
    let twist = Twist::new(Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.2));
    let mut log = Log::new();
    log.ros2("/leds", "pbvs_msgs/msg/LedObservation")
        .ros2("/tool", "geometry_msgs/msg/TwistStamped")
        .ros2("/tf", "tf2_msgs/msg/TFMessage")
        .ros2("/tf_static", "tf2_msgs/msg/TFMessage");
    log.put("/tf_static", 0, &tf(0, &[("tool0", "camera", tool_from_camera)]));
    for k in 0..4u64 {
        let t = k * 80 * MS;
        log.put("/tf", t, &tf(t, &[("base_link", "tool0", base_from_tool)]));
        log.put("/leds", t, &encode::led_observation(Timestamp(t), "camera", &points(&pose(k), true)));
        let frame = ["tool0", "base_link", "nowhere", "camera"][k as usize];
        log.put("/tool", t, &encode::twist_stamped(Timestamp(t), frame, &twist));
    }
    let e = read_episode(&log.bytes()).unwrap();
    assert_eq!(e.twists.len(), 3, "the twist in an unknown frame is dropped");
    // tool0 is rigidly attached: the adjoint. camera_from_tool = (R, p): ω_c = R ω, v_c = R v + p × ω_c.
    let c_from_t = tool_from_camera.inverse();
    let w_c = c_from_t.rotation * twist.angular;
    let v_c = c_from_t.rotation * twist.linear + c_from_t.translation.vector.cross(&w_c);
    assert!((e.twists[0].1.angular - w_c).norm() < 1e-12 && (e.twists[0].1.linear - v_c).norm() < 1e-12);
    // base_link moves relative to the camera: rotated only.
    let c_from_b = (base_from_tool * tool_from_camera).inverse();
    assert!((e.twists[1].1.linear - c_from_b.rotation * twist.linear).norm() < 1e-12);
    assert_eq!(e.twists[2].1, twist, "already in the camera frame");
    let actions: Vec<TwistAction> = e
        .warnings
        .iter()
        .filter_map(|w| match w {
            ReadWarning::TwistFrame { action, .. } => Some(*action),
            _ => None,
        })
        .collect();
    assert_eq!(actions, vec![TwistAction::Rotated, TwistAction::Dropped, TwistAction::Transformed]);
}

#[test]
fn a_broken_topic_pbvs_does_not_use_is_reported_not_fatal() {
    let mut log = Log::new();
    log.ros2("/leds", "pbvs_msgs/msg/LedObservation").ros2("/other_pose", "geometry_msgs/msg/PoseStamped");
    log.put("/leds", 0, &encode::led_observation(Timestamp(0), "camera", &points(&pose(0), true)));
    log.put("/other_pose", 0, &[0, 1, 0, 0, 7]);
    let e = read_episode(&log.bytes()).unwrap();
    assert_eq!(e.observations.len(), 1);
    assert!(e.topics["/other_pose"].note.as_deref().unwrap().starts_with("not decoded: message 0"));
    let _ = warning(&e, "undecoded");
    // The same bytes on a topic that is used: skipped and counted, the good messages on either
    // side kept; a used topic of nothing but such messages is the reader's typed error.
    let mut log = Log::new();
    log.ros2("/leds", "pbvs_msgs/msg/LedObservation");
    log.put("/leds", 0, &encode::led_observation(Timestamp(0), "camera", &points(&pose(0), true)));
    log.put("/leds", 80 * MS, &[0, 1, 0, 0, 7]);
    log.put(
        "/leds",
        160 * MS,
        &encode::led_observation(Timestamp(160 * MS), "camera", &points(&pose(2), true)),
    );
    let e = read_episode(&log.bytes()).unwrap();
    assert_eq!(e.observations.len(), 2);
    assert!(matches!(warning(&e, "skipped"), ReadWarning::Skipped { count: 1, of: 3, index: 1, .. }));
    let mut log = Log::new();
    log.ros2("/leds", "pbvs_msgs/msg/LedObservation");
    log.put("/leds", 80 * MS, &[0, 1, 0, 0, 7]);
    match read_episode(&log.bytes()) {
        Err(DatasetError::Schema { topic, index: 0, .. }) => assert_eq!(topic, "/leds"),
        other => panic!("{other:?}"),
    }
}
