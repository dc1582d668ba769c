//! Camera images in logs: written as PNG in both formats, read back pixel for pixel, converted
//! between formats, raw images decoded, and an image log without LED points read as one frame
//! per image.

use std::collections::BTreeMap;
use std::io::Cursor;

use pbvs_core::{LedTarget, PinholeIntrinsics, Timestamp};
use pbvs_datasets::image::{DecodedImage, ImageData, base64_encode};
use pbvs_datasets::{EpisodeWriter, LogFormat, Role, read_episode, topics};

fn image(k: u16, bits: u8) -> DecodedImage {
    let (w, h) = (40u32, 30u32);
    let max = if bits == 8 { 255 } else { 4095 };
    let pixels = (0..w * h).map(|i| ((i as u16).wrapping_mul(31).wrapping_add(k * 7)) % (max + 1)).collect();
    DecodedImage { width: w, height: h, bit_depth: if bits == 8 { 8 } else { 16 }, pixels }
}

fn image_log(format: LogFormat, bits: u8) -> Vec<u8> {
    let mut cursor = Cursor::new(Vec::new());
    let mut w = EpisodeWriter::options().format(format).create(&mut cursor).unwrap();
    w.write_calibration(&PinholeIntrinsics::centred(800.0, 40, 30), Timestamp(0)).unwrap();
    w.write_target(&LedTarget::tetrahedron(0.1), Timestamp(0)).unwrap();
    for k in 0..3u16 {
        w.write_image(Timestamp(u64::from(k) * 80_000_000), &image(k, bits)).unwrap();
    }
    w.finish().unwrap();
    cursor.into_inner()
}

#[test]
fn images_round_trip_in_both_formats_and_an_image_log_has_one_frame_per_image() {
    for format in [LogFormat::Json, LogFormat::Ros2] {
        for bits in [8, 12] {
            let bytes = image_log(format, bits);
            let e = read_episode(&bytes).unwrap();
            assert_eq!(e.images.len(), 3, "{format:?}");
            let topic = e.topic_of(Role::Image).unwrap();
            assert_eq!(
                topic,
                if format == LogFormat::Json { topics::IMAGE } else { topics::IMAGE_COMPRESSED }
            );
            for (k, logged) in e.images.iter().enumerate() {
                assert!(matches!(logged.data, ImageData::Png(_)));
                assert_eq!(logged.stamp, Timestamp(k as u64 * 80_000_000));
                assert_eq!(
                    logged.decode().unwrap(),
                    image(k as u16, bits),
                    "{format:?} {bits} bits, image {k}"
                );
            }
            // No LED topic: a frame per image, without points (to be detected).
            assert_eq!(e.observations.len(), 3);
            assert!(e.observations.iter().all(|o| o.points.is_empty()));
            // Converted to the other format and back: the same pixels.
            let mut out = Cursor::new(Vec::new());
            let other = if format == LogFormat::Json { LogFormat::Ros2 } else { LogFormat::Json };
            let mut w = EpisodeWriter::options().format(other).create(&mut out).unwrap();
            w.write_episode(&e).unwrap();
            w.finish().unwrap();
            let back = read_episode(&out.into_inner()).unwrap();
            assert_eq!(back.images.len(), 3);
            for (a, b) in e.images.iter().zip(&back.images) {
                assert_eq!(a.decode().unwrap(), b.decode().unwrap());
            }
        }
    }
}

fn raw_json_log(schema: &str, payloads: &[String]) -> Vec<u8> {
    let mut cursor = Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new().create(&mut cursor).unwrap();
        let s = w.add_schema(schema, "jsonschema", b"{}").unwrap();
        let c = w.add_channel(s, "/my/camera/image", "json", &BTreeMap::new()).unwrap();
        for (i, p) in payloads.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: c,
                sequence: i as u32,
                log_time: (i as u64 + 1) * 1_000_000,
                publish_time: 0,
            };
            w.write_to_known_channel(&header, p.as_bytes()).unwrap();
        }
        w.finish().unwrap();
    }
    cursor.into_inner()
}

#[test]
fn raw_images_decode_and_bad_ones_are_typed_errors() {
    let raw = |encoding: &str, width: u32, step: u32, data: &[u8], i: u64| {
        format!(
            r#"{{"timestamp":{{"sec":0,"nsec":{}}},"frame_id":"cam","width":{width},"height":2,"encoding":"{encoding}","step":{step},"data":"{}"}}"#,
            (i + 1) * 1_000_000,
            base64_encode(data)
        )
    };
    let bytes = raw_json_log(
        "foxglove.RawImage",
        &[
            raw("mono8", 2, 2, &[1, 2, 3, 4], 0),
            raw("mono16", 2, 4, &[1, 0, 0, 1, 2, 0, 0, 2], 1),
            raw("yuv422", 2, 4, &[0; 8], 2),
            raw("mono8", 2, 2, &[1, 2, 3], 3),
        ],
    );
    let e = read_episode(&bytes).unwrap();
    assert_eq!(e.topic_of(Role::Image), Some("/my/camera/image"), "found by its type");
    assert_eq!(e.images.len(), 4);
    assert_eq!(e.images[0].decode().unwrap().pixels, vec![1, 2, 3, 4]);
    assert_eq!(e.images[1].decode().unwrap().pixels, vec![1, 256, 2, 512], "little-endian mono16");
    assert_eq!(e.images[2].decode().unwrap_err().kind(), "encoding");
    assert_eq!(e.images[3].decode().unwrap_err().kind(), "data_length");
    // A JPEG is kept and named when decoded, not guessed at; the log stays readable.
    let jpeg =
        r#"{"timestamp":{"sec":0,"nsec":1000000},"frame_id":"cam","data":"AAAA","format":"jpeg"}"#.to_owned();
    let e = read_episode(&raw_json_log("foxglove.CompressedImage", &[jpeg])).unwrap();
    assert_eq!(e.images.len(), 1);
    let err = e.images[0].decode().unwrap_err();
    assert!(err.kind() == "encoding" && err.to_string().contains("jpeg"), "{err}");
}

/// A dark camera's frames and an all-white one compress far beyond 64:1 (here above 1,000:1)
/// in a valid MCAP file that any reader opens: they are read, not refused as corrupt. zstd's
/// own limit (an RLE block, 4 bytes for 128 KiB) is what bounds a chunk's claim.
#[test]
fn frames_that_compress_a_thousandfold_are_read() {
    let (w, h) = (1024u32, 1024u32);
    let frame = |value: u8, i: u64| {
        format!(
            r#"{{"timestamp":{{"sec":0,"nsec":{}}},"frame_id":"cam","width":{w},"height":{h},"encoding":"mono8","step":{w},"data":"{}"}}"#,
            (i + 1) * 1_000_000,
            base64_encode(&vec![value; (w * h) as usize])
        )
    };
    let payloads = vec![frame(0, 0), frame(0, 1), frame(255, 2)];
    let raw: usize = payloads.iter().map(String::len).sum();
    let bytes = raw_json_log("foxglove.RawImage", &payloads);
    assert!(raw / bytes.len() > 1000, "{raw} bytes in {}: a {}:1 file", bytes.len(), raw / bytes.len());
    let e = read_episode(&bytes).unwrap();
    assert_eq!(e.images.len(), 3);
    assert!(e.images[1].decode().unwrap().pixels.iter().all(|&v| v == 0));
    assert!(e.images[2].decode().unwrap().pixels.iter().all(|&v| v == 255));
}
