//! Write, read back, compare; truncation, corruption, schema violations, unknown topics.

use std::collections::BTreeMap;
use std::io::Cursor;

use pbvs_core::{
    LedPoint, LedTarget, Observation, PinholeIntrinsics, PoseEstimate, Situation, Timestamp, Twist,
    nalgebra::{Point2, Vector3},
};
use pbvs_datasets::{DatasetError, EpisodeWriter, read_episode, topics};
use proptest::prelude::*;

fn observation(k: u64, labelled: bool) -> Observation {
    let c_from_o =
        Situation::new(0.01 * k as f64, -0.02, 0.5 + 0.01 * k as f64, 5.0, -3.0, 2.0 * k as f64).to_pose();
    let intr = PinholeIntrinsics::default();
    let points = LedTarget::default()
        .points_in_object()
        .iter()
        .enumerate()
        .map(|(id, p)| {
            let uv = intr.project(&(c_from_o * p)).unwrap();
            LedPoint {
                id: labelled.then_some(id as u32),
                uv: Point2::new(uv.x + 0.123456789 * k as f64, uv.y),
            }
        })
        .collect();
    Observation { stamp: Timestamp(k * 80_000_000), points, ground_truth_c_from_o: Some(c_from_o) }
}

fn write_log(frames: u64, flush_every: u32, chunk_size: u64) -> Vec<u8> {
    let mut cursor = Cursor::new(Vec::new());
    {
        let mut w = EpisodeWriter::options()
            .flush_every(flush_every)
            .chunk_size(chunk_size)
            .create(&mut cursor)
            .unwrap();
        let mut meta = BTreeMap::new();
        meta.insert("seed".to_owned(), "42".to_owned());
        w.write_metadata("pbvs", meta).unwrap();
        w.write_calibration(&PinholeIntrinsics::default(), Timestamp(0)).unwrap();
        w.write_target(&LedTarget::default(), Timestamp(0)).unwrap();
        for k in 0..frames {
            let obs = observation(k, k % 2 == 0);
            w.write_observation(&obs).unwrap();
            let est = PoseEstimate::from_pose(obs.stamp, obs.ground_truth_c_from_o.unwrap());
            w.write_estimate(obs.stamp, "posit", Some(&est), None).unwrap();
            w.write_twist(obs.stamp, &Twist::new(Vector3::new(0.1, 0.0, -0.2), Vector3::new(0.0, 0.01, 0.0)))
                .unwrap();
        }
        w.finish().unwrap();
    }
    cursor.into_inner()
}

#[test]
fn every_message_reads_back_identical() {
    let bytes = write_log(50, 10, 4096);
    let e = read_episode(&bytes).unwrap();
    assert!(e.truncated.is_none());
    assert_eq!(e.observations.len(), 50);
    for (k, obs) in e.observations.iter().enumerate() {
        let written = observation(k as u64, k % 2 == 0);
        assert_eq!(obs.points, written.points, "frame {k}: bit-identical pixels and ids");
        let (a, b) = (obs.ground_truth_c_from_o.unwrap(), written.ground_truth_c_from_o.unwrap());
        assert_eq!(a.translation, b.translation);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-15);
    }
    assert_eq!(e.intrinsics, Some(PinholeIntrinsics::default()));
    assert_eq!(e.target.as_ref().unwrap().points_in_object(), LedTarget::default().points_in_object());
    assert_eq!(e.twists.len(), 50);
    assert_eq!(e.estimates.len(), 50);
    assert_eq!(e.metadata["pbvs"]["seed"], "42");
    assert_eq!(e.topics[topics::LEDS].count, 50);
    assert_eq!(e.topics[topics::LEDS].schema, "pbvs.LedObservation");
    assert!(e.has_ground_truth());
}

#[test]
fn a_truncated_file_keeps_every_complete_chunk() {
    let bytes = write_log(100, 10, 1 << 20);
    let full = read_episode(&bytes).unwrap();
    let mut last = 0;
    for cut in (8..bytes.len()).step_by(97) {
        let e = read_episode(&bytes[..cut]).unwrap_or_else(|err| panic!("cut at {cut}: {err}"));
        assert!(e.truncated.is_some(), "cut at {cut} must be reported");
        assert!(e.observations.len() >= last, "more bytes never give fewer frames");
        assert_eq!(e.observations[..], full.observations[..e.observations.len()], "a prefix of the frames");
        last = e.observations.len();
    }
    // flushed every 10 frames: a file cut just before its summary loses nothing
    assert!(last >= 90, "{last}");
    assert!(matches!(read_episode(&bytes[..5]), Err(DatasetError::Mcap(_))));
}

#[test]
fn a_writer_killed_half_way_leaves_a_readable_file() {
    let dir = std::env::temp_dir().join(format!("pbvs-datasets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("killed.mcap");
    let file = std::fs::File::create(&path).unwrap();
    let mut w = EpisodeWriter::options().flush_every(10).create(std::io::BufWriter::new(file)).unwrap();
    for k in 0..95 {
        w.write_observation(&observation(k, true)).unwrap();
    }
    // The process dies: no finish(), no Drop, buffers as the OS has them.
    std::mem::forget(w);
    let bytes = std::fs::read(&path).unwrap();
    let e = read_episode(&bytes).unwrap();
    assert!(e.truncated.is_some());
    assert!(e.observations.len() >= 80, "{} of 95 frames survived", e.observations.len());
}

fn raw_log(topic: &str, schema: &str, payloads: &[&[u8]]) -> Vec<u8> {
    let mut cursor = Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new().create(&mut cursor).unwrap();
        let s = w.add_schema(schema, "jsonschema", b"{}").unwrap();
        let c = w.add_channel(s, topic, "json", &BTreeMap::new()).unwrap();
        let other_s = w.add_schema("someone.Else", "jsonschema", b"{}").unwrap();
        let other = w.add_channel(other_s, "/their/topic", "json", &BTreeMap::new()).unwrap();
        for (i, p) in payloads.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: c,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: 0,
            };
            w.write_to_known_channel(&header, p).unwrap();
            let header = mcap::records::MessageHeader {
                channel_id: other,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: 0,
            };
            w.write_to_known_channel(&header, b"not json at all").unwrap();
        }
        w.finish().unwrap();
    }
    cursor.into_inner()
}

/// A message that breaks its schema is skipped and counted, with its topic and index; the
/// messages around it are kept. A topic none of whose messages decodes, or logged under
/// another schema, is refused by name.
#[test]
fn schema_violations_name_topic_and_index_and_unknown_topics_are_tolerated() {
    let good: &[u8] =
        br#"{"timestamp":{"sec":0,"nsec":0},"frame_id":"camera","points":[{"id":null,"u":1.0,"v":2.0}]}"#;
    let bad: &[u8] = br#"{"timestamp":{"sec":0,"nsec":0},"frame_id":"camera","points":5}"#;
    let e = read_episode(&raw_log(topics::LEDS, "pbvs.LedObservation", &[good, good])).unwrap();
    assert_eq!(e.observations.len(), 2);
    assert_eq!(e.observations[0].points[0].id, None);
    assert_eq!(e.topics["/their/topic"].count, 2, "unknown topic counted, not decoded");
    let later: &[u8] =
        br#"{"timestamp":{"sec":0,"nsec":5},"frame_id":"camera","points":[{"id":null,"u":1.0,"v":2.0}]}"#;
    let e = read_episode(&raw_log(topics::LEDS, "pbvs.LedObservation", &[good, bad, later])).unwrap();
    assert_eq!(e.observations.len(), 2, "the good messages on both sides are kept");
    let skipped: Vec<_> = e.warnings.iter().filter(|w| w.kind() == "skipped").collect();
    match skipped.as_slice() {
        [pbvs_datasets::ReadWarning::Skipped { topic, count: 1, of: 3, index: 1, .. }] => {
            assert_eq!(topic, topics::LEDS)
        }
        other => panic!("expected one skipped-message warning, got {other:?}"),
    }
    match read_episode(&raw_log(topics::LEDS, "pbvs.LedObservation", &[bad, bad])) {
        Err(DatasetError::Schema { topic, index, .. }) => {
            assert_eq!((topic.as_str(), index), (topics::LEDS, 0))
        }
        other => panic!("expected a schema error, got {other:?}"),
    }
    match read_episode(&raw_log(topics::LEDS, "wrong.Schema", &[good])) {
        Err(DatasetError::Schema { topic, .. }) => assert_eq!(topic, topics::LEDS),
        other => panic!("expected a schema error, got {other:?}"),
    }
    assert!(matches!(
        read_episode(&raw_log("/just/other", "x.Y", &[good])),
        Err(DatasetError::MissingTopic { topic: topics::LEDS })
    ));
}

#[test]
fn an_absurd_chunk_size_is_refused_before_allocating() {
    let mut bytes = write_log(5, 0, 1 << 20);
    // The first chunk record follows the header record; set its uncompressed size to 2⁶².
    let mut offset = 8;
    loop {
        let op = bytes[offset];
        let len = u64::from_le_bytes(bytes[offset + 1..offset + 9].try_into().unwrap()) as usize;
        if op == 0x06 {
            bytes[offset + 9 + 16..offset + 9 + 24].copy_from_slice(&(1u64 << 62).to_le_bytes());
            break;
        }
        offset += 9 + len;
    }
    assert!(matches!(read_episode(&bytes), Err(DatasetError::TooLarge { .. })));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(tail in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let mut bytes = b"\\x89MCAP0\\r\\n".to_vec();
        bytes.extend_from_slice(&tail);
        let _ = read_episode(&bytes);
        let _ = read_episode(&tail);
    }

    #[test]
    fn corrupted_logs_never_panic(flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
        let mut bytes = write_log(6, 2, 2048);
        for (at, value) in flips {
            let i = at % bytes.len();
            bytes[i] = value;
        }
        let _ = read_episode(&bytes);
    }
}

/// Regression (found by `corrupted_logs_never_panic`): inside a zstd chunk, a record whose length
/// field is corrupt made the decompressor reserve the claimed 2⁵⁸ bytes and abort the process.
#[test]
fn a_corrupt_record_length_inside_a_compressed_chunk_is_an_error_not_an_abort() {
    // Inner records: a Message record (opcode 0x05) claiming 2⁵⁸ bytes.
    let mut inner = vec![0x05u8];
    inner.extend_from_slice(&(1u64 << 58).to_le_bytes());
    inner.extend_from_slice(&[0u8; 64]);
    let compressed = zstd::encode_all(&inner[..], 3).unwrap();
    // Chunk body: start, end, uncompressed size, crc (0 = none), "zstd", records length, records.
    let mut body = Vec::new();
    body.extend_from_slice(&0u64.to_le_bytes());
    body.extend_from_slice(&0u64.to_le_bytes());
    body.extend_from_slice(&(inner.len() as u64).to_le_bytes());
    body.extend_from_slice(&0u32.to_le_bytes());
    body.extend_from_slice(&4u32.to_le_bytes());
    body.extend_from_slice(b"zstd");
    body.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
    body.extend_from_slice(&compressed);
    // File: magic, header record (profile "", library ""), the chunk, no footer (truncated).
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    bytes.push(0x01);
    bytes.extend_from_slice(&8u64.to_le_bytes());
    bytes.extend_from_slice(&0u32.to_le_bytes());
    bytes.extend_from_slice(&0u32.to_le_bytes());
    bytes.push(0x06);
    bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&body);
    bytes.push(0x02); // a complete footer record: summary start, summary offset start, crc
    bytes.extend_from_slice(&20u64.to_le_bytes());
    bytes.extend_from_slice(&[0u8; 20]);
    bytes.extend_from_slice(b"\x89MCAP0\r\n");
    assert!(read_episode(&bytes).is_err(), "a typed error, and no 2⁵⁸-byte allocation");
}

mod background {
    use std::io::{Cursor, Seek, SeekFrom, Write};

    use pbvs_core::{LedPoint, Observation, PbvsState, PoseEstimate, Timestamp, Twist, nalgebra::Point2};
    use pbvs_datasets::{BackgroundWriter, DatasetError, EpisodeWriter, StepMessages, read_episode};

    fn step(k: u64) -> StepMessages {
        let stamp = Timestamp(k * 80_000_000);
        let points =
            (0..4).map(|i| LedPoint { id: Some(i), uv: Point2::new(100.0 + k as f64, 50.0 * f64::from(i)) });
        StepMessages {
            stamp,
            observation: Some(Observation { stamp, points: points.collect(), ground_truth_c_from_o: None }),
            estimate: Some(PoseEstimate::from_pose(stamp, pbvs_core::Pose::identity())),
            error: None,
            twist: Twist::zero(),
            true_state: Some(PbvsState::from_cd_from_c(&pbvs_core::Pose::identity())),
            estimated_state: Some(PbvsState::from_cd_from_c(&pbvs_core::Pose::identity())),
            image: None,
        }
    }

    fn direct(n: u64) -> Vec<u8> {
        let mut bytes = Cursor::new(Vec::new());
        let mut w = EpisodeWriter::options().create(&mut bytes).unwrap();
        for k in 0..n {
            let s = step(k);
            w.write_observation(s.observation.as_ref().unwrap()).unwrap();
            w.write_estimate(s.stamp, "posit", s.estimate.as_ref(), None).unwrap();
            w.write_twist(s.stamp, &s.twist).unwrap();
            w.write_state(s.stamp, s.true_state.as_ref().unwrap(), false).unwrap();
            w.write_state(s.stamp, s.estimated_state.as_ref().unwrap(), true).unwrap();
        }
        w.finish().unwrap();
        bytes.into_inner()
    }

    /// A `Write + Seek` sink shared with the test, to read what the thread wrote.
    #[derive(Clone, Default)]
    struct Shared(std::sync::Arc<std::sync::Mutex<Cursor<Vec<u8>>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().write(b)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    impl Seek for Shared {
        fn seek(&mut self, p: SeekFrom) -> std::io::Result<u64> {
            self.0.lock().unwrap().seek(p)
        }
    }

    #[test]
    fn writes_the_same_bytes_as_the_direct_writer() {
        let sink = Shared::default();
        let bw = BackgroundWriter::spawn(
            EpisodeWriter::options().create(sink.clone()).unwrap(),
            "posit".into(),
            4,
        )
        .unwrap();
        for k in 0..300 {
            bw.send(step(k)).unwrap();
        }
        bw.finish().unwrap();
        let bytes = sink.0.lock().unwrap().get_ref().clone();
        assert_eq!(bytes, direct(300));
        assert_eq!(read_episode(&bytes).unwrap().observations.len(), 300);
    }

    #[test]
    fn dropping_without_finish_still_closes_the_log() {
        let sink = Shared::default();
        {
            let bw = BackgroundWriter::spawn(
                EpisodeWriter::options().create(sink.clone()).unwrap(),
                "x".into(),
                8,
            )
            .unwrap();
            for k in 0..10 {
                bw.send(step(k)).unwrap();
            }
        }
        let bytes = sink.0.lock().unwrap().get_ref().clone();
        let log = read_episode(&bytes).unwrap();
        assert!(log.truncated.is_none());
        assert_eq!(log.observations.len(), 10);
    }

    /// Fails every write after `budget` bytes.
    struct Failing {
        inner: Cursor<Vec<u8>>,
        budget: usize,
    }
    impl Write for Failing {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            if self.inner.get_ref().len() + b.len() > self.budget {
                return Err(std::io::Error::other("disk full"));
            }
            self.inner.write(b)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    impl Seek for Failing {
        fn seek(&mut self, p: SeekFrom) -> std::io::Result<u64> {
            self.inner.seek(p)
        }
    }

    #[test]
    fn a_write_error_reaches_the_sender_and_finish() {
        let sink = Failing { inner: Cursor::new(Vec::new()), budget: 20_000 };
        let bw =
            BackgroundWriter::spawn(EpisodeWriter::options().create(sink).unwrap(), "x".into(), 2).unwrap();
        let sent = (0..10_000).take_while(|&k| bw.send(step(k)).is_ok()).count();
        assert!(sent < 10_000, "the sender must learn that the writer stopped");
        let err = bw.finish().unwrap_err();
        assert!(matches!(&err, DatasetError::Mcap(_) | DatasetError::Io(_)), "{err:?}");
        // The cause is in the error's chain (what `pbvs` prints), once.
        let mut chain = err.to_string();
        let mut source = std::error::Error::source(&err);
        while let Some(e) = source {
            chain += &format!(": {e}");
            source = e.source();
        }
        assert_eq!(chain.matches("disk full").count(), 1, "{chain}");
    }
}

/// Found by `cargo fuzz` (datasets/fuzz): a metadata record whose string claims ~4 GB made mcap
/// reserve that much before reading. Now the lengths inside a record are checked first.
#[test]
fn lengths_inside_a_record_are_checked_before_allocating() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/regressions/read_episode/metadata-string-4gb.mcap");
    let bytes = std::fs::read(path).unwrap();
    match read_episode(&bytes) {
        Err(DatasetError::CorruptRecord { claimed, available, .. }) => assert!(claimed > available),
        other => panic!("expected CorruptRecord, got {other:?}"),
    }
    // The same by construction: a valid log whose metadata name claims 0xFFFF_FFF0 bytes.
    let mut cursor = std::io::Cursor::new(Vec::new());
    let mut w = EpisodeWriter::options().create(&mut cursor).unwrap();
    w.write_metadata("pbvs", [("k".to_owned(), "v".to_owned())].into()).unwrap();
    w.write_observation(&Observation::default()).unwrap();
    w.finish().unwrap();
    let mut bytes = cursor.into_inner();
    // Metadata record: opcode 0x0C, u64 length, then the name's u32 length "4" and "pbvs".
    let at = bytes.windows(8).position(|w| w == [4, 0, 0, 0, b'p', b'b', b'v', b's']).unwrap();
    assert_eq!(bytes[at - 9], 0x0C);
    bytes[at..at + 4].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
    assert!(matches!(read_episode(&bytes), Err(DatasetError::CorruptRecord { opcode: 0x0C, .. })));
}
