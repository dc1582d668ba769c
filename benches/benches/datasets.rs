//! MCAP logs: replay (decode + POSIT) of a generated 100k-frame log, and what recording adds to a
//! loop step: on the loop thread, and with the background writer (the loop thread's share).

use std::hint::black_box;
use std::io::Cursor;
use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use pbvs_benches::{FAR, NEAR, observe};
use pbvs_control::{NonlinearPbvs, ServoLoop};
use pbvs_core::{LedTarget, PinholeIntrinsics, PoseEstimator, Timestamp};
use pbvs_datasets::{BackgroundWriter, EpisodeWriter, StepMessages, read_episode};
use pbvs_estimators::{Passthrough, Posit};
use pbvs_plants::SimulatedEyeInHand;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const FRAMES: u64 = 100_000;

fn log_bytes() -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let target = LedTarget::default();
    let mut cursor = Cursor::new(Vec::new());
    let mut w = EpisodeWriter::options().create(&mut cursor).unwrap();
    w.write_calibration(&PinholeIntrinsics::default(), Timestamp(0)).unwrap();
    w.write_target(&target, Timestamp(0)).unwrap();
    let pose = FAR.to_pose();
    for k in 0..FRAMES {
        let mut obs = observe(&target, &pose, 0.5, &mut rng);
        obs.stamp = Timestamp(k * 40_000_000);
        obs.ground_truth_c_from_o = None;
        w.write_observation(&obs).unwrap();
    }
    w.finish().unwrap();
    cursor.into_inner()
}

/// A ROS 2 bag as a robot records one: CameraInfo once, then per frame a
/// `vision_msgs/Detection2DArray` of the LEDs (ids as class ids) and a `TwistStamped`.
fn ros2_bag_bytes() -> Vec<u8> {
    use pbvs_datasets::ros2::{encode, types};
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let target = LedTarget::default();
    let mut w = mcap::WriteOptions::new().profile("ros2").create(Cursor::new(Vec::new())).unwrap();
    let channel = |w: &mut mcap::Writer<_>, topic: &str, ty: &str| {
        let schema = w.add_schema(ty, "ros2msg", types::schema_text(ty).as_bytes()).unwrap();
        w.add_channel(schema, topic, "cdr", &std::collections::BTreeMap::new()).unwrap()
    };
    let info = channel(&mut w, "/camera/camera_info", "sensor_msgs/msg/CameraInfo");
    let leds = channel(&mut w, "/leds/detections", "vision_msgs/msg/Detection2DArray");
    let twist = channel(&mut w, "/servo/twist", "geometry_msgs/msg/TwistStamped");
    let header = |channel_id, t: u64| mcap::records::MessageHeader {
        channel_id,
        sequence: 0,
        log_time: t,
        publish_time: t,
    };
    let calibration = pbvs_datasets::CameraCalibration::pinhole(&PinholeIntrinsics::default(), "camera");
    w.write_to_known_channel(&header(info, 0), &encode::camera_info(Timestamp(0), &calibration)).unwrap();
    let pose = FAR.to_pose();
    let v = pbvs_core::Twist::new(
        pbvs_core::nalgebra::Vector3::new(0.01, 0.0, 0.02),
        pbvs_core::nalgebra::Vector3::zeros(),
    );
    for k in 0..FRAMES {
        let t = Timestamp(k * 40_000_000);
        let obs = observe(&target, &pose, 0.5, &mut rng);
        w.write_to_known_channel(&header(leds, t.0), &encode::detections(t, "camera", &obs.points, 9.0))
            .unwrap();
        w.write_to_known_channel(&header(twist, t.0), &encode::twist_stamped(t, "camera", &v)).unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

fn replay(c: &mut Criterion) {
    let bytes = log_bytes();
    let mut g = c.benchmark_group("replay");
    g.sample_size(10);
    g.throughput(Throughput::Elements(FRAMES));
    g.bench_function("decode", |b| b.iter(|| read_episode(black_box(&bytes)).unwrap().observations.len()));
    let mut posit = Posit::new(PinholeIntrinsics::default(), LedTarget::default());
    g.bench_function("decode+posit", |b| {
        b.iter(|| {
            let log = read_episode(black_box(&bytes)).unwrap();
            log.observations.iter().filter(|o| posit.estimate(o).is_ok()).count()
        })
    });
    let bag = ros2_bag_bytes();
    assert_eq!(read_episode(&bag).unwrap().observations.len(), FRAMES as usize);
    g.bench_function("ros2-decode", |b| b.iter(|| read_episode(black_box(&bag)).unwrap().observations.len()));
    g.bench_function("ros2-decode+posit", |b| {
        b.iter(|| {
            let log = read_episode(black_box(&bag)).unwrap();
            log.observations.iter().filter(|o| posit.estimate(o).is_ok()).count()
        })
    });
    g.finish();
}

fn recording(c: &mut Criterion) {
    let k = PinholeIntrinsics::default();
    let make = || {
        let plant =
            SimulatedEyeInHand::new(k, LedTarget::default(), NEAR.to_pose(), ChaCha8Rng::seed_from_u64(1))
                .noise_std_px(0.5);
        let mut servo = ServoLoop::new(
            plant,
            Posit::new(k, LedTarget::default()),
            Passthrough::default(),
            NonlinearPbvs::new(FAR.to_pose()),
        );
        for i in 0..400 {
            servo.step(i).unwrap();
        }
        servo
    };
    let mut g = c.benchmark_group("loop_step");
    let mut plain = make();
    let mut i = 400;
    g.bench_function("without-recording", |b| {
        b.iter(|| {
            i += 1;
            plain.step(black_box(i)).unwrap()
        })
    });
    let mut recorded = make();
    let mut w = EpisodeWriter::options().create(Cursor::new(Vec::with_capacity(1 << 26))).unwrap();
    let mut j = 400;
    g.bench_function("with-recording", |b| {
        b.iter(|| {
            j += 1;
            let s = recorded.step(black_box(j)).unwrap();
            w.write_observation(&s.observation).unwrap();
            w.write_estimate(s.stamp, "posit", s.estimate.as_ref(), s.estimator_error.as_ref()).unwrap();
            w.write_twist(s.stamp, &s.twist).unwrap();
            if let Some(t) = &s.true_state {
                w.write_state(s.stamp, t, false).unwrap();
            }
            if let Some(e) = &s.estimated_state {
                w.write_state(s.stamp, e, true).unwrap();
            }
        })
    });
    // The background recorder: what the loop thread pays per step (copy + send) while the writer
    // thread keeps up, as it does at the real 80 ms period. Only the send is timed; between
    // steps the bench waits (untimed) until the writer has drained its queue.
    let mut background = make();
    let bw = BackgroundWriter::spawn(
        EpisodeWriter::options().create(Cursor::new(Vec::with_capacity(1 << 26))).unwrap(),
        "posit".into(),
        256,
    )
    .unwrap();
    let mut m = 400;
    g.bench_function("recording-send-to-background-writer", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                m += 1;
                let s = background.step(m).unwrap();
                let start = Instant::now();
                bw.send(StepMessages {
                    stamp: s.stamp,
                    observation: Some(s.observation.clone()),
                    estimate: s.estimate.clone(),
                    error: s.estimator_error.clone(),
                    twist: s.twist,
                    true_state: s.true_state,
                    estimated_state: s.estimated_state,
                    image: None,
                })
                .unwrap();
                total += start.elapsed();
                while bw.backlog() > 0 {
                    std::thread::yield_now();
                }
            }
            total
        })
    });
    g.finish();
    bw.finish().unwrap();
}

criterion_group!(benches, replay, recording);
criterion_main!(benches);
