//! The tracks CSV: what parses, and the line every malformed file is reported at.

use pbvs_core::{LedTarget, Timestamp};
use pbvs_datasets::{DatasetError, parse_led_tracks};

fn error_line(text: &str) -> (usize, String) {
    match parse_led_tracks(text, Some(&LedTarget::default())) {
        Err(DatasetError::Csv { line, message }) => (line, message),
        other => panic!("expected a CSV error, got {other:?}"),
    }
}

#[test]
fn rows_group_into_images() {
    let text =
        "# my tracker\n\nstamp_ns,led_id,u_px,v_px\n0,0,1.5,2.5\n0,,3,4\n80,1,5,6\n160,,,\n240,3,7,8\n";
    let frames = parse_led_tracks(text, Some(&LedTarget::default())).unwrap();
    assert_eq!(frames.len(), 4);
    assert_eq!(frames[0].stamp, Timestamp(0));
    assert_eq!(frames[0].points.len(), 2);
    assert_eq!(
        (frames[0].points[0].id, frames[0].points[0].uv.x, frames[0].points[0].uv.y),
        (Some(0), 1.5, 2.5)
    );
    assert_eq!(frames[0].points[1].id, None);
    assert_eq!(frames[2].stamp, Timestamp(160));
    assert!(frames[2].points.is_empty(), "an image with no LED");
    assert!(frames.iter().all(|f| f.ground_truth_c_from_o.is_none()));
}

#[test]
fn columns_may_come_in_any_order_with_extras() {
    let text = "u_px,v_px,quality,led_id,stamp_ns\n10,20,0.9,2,5\n";
    let frames = parse_led_tracks(text, None).unwrap();
    assert_eq!(frames[0].stamp, Timestamp(5));
    assert_eq!(frames[0].points[0].id, Some(2));
    assert_eq!(frames[0].points[0].uv.y, 20.0);
}

#[test]
fn malformed_files_name_their_line() {
    let h = "stamp_ns,led_id,u_px,v_px\n";
    assert_eq!(error_line("").0, 1);
    assert!(error_line("stamp_ns,led_id,u_px\n0,0,1\n").1.contains("v_px"));
    assert_eq!(error_line(&format!("{h}0,0,1,2\nx,0,1,2\n")).0, 3);
    assert!(error_line(&format!("{h}0,0,nan,2\n")).1.contains("finite"));
    assert!(error_line(&format!("{h}0,0,inf,2\n")).1.contains("finite"));
    assert!(error_line(&format!("{h}0,-1,1,2\n")).1.contains("led_id"));
    assert!(error_line(&format!("{h}0,9,1,2\n")).1.contains("4 LEDs"));
    assert_eq!(
        error_line(&format!("{h}0,0,1,2\n0,0,3,4\n")),
        (3, "led_id 0 twice in the image at 0 ns".into())
    );
    assert!(error_line(&format!("{h}80,0,1,2\n0,1,1,2\n")).1.contains("stamps must increase"));
    assert!(error_line(&format!("{h}0,0,1\n")).1.contains("fields"));
    assert!(error_line(&format!("{h}0,0,,2\n")).1.contains("u_px"));
    assert!(error_line(h).1.contains("no rows"));
}

/// A spreadsheet's export starts with a UTF-8 byte-order mark: it is not part of the first
/// column's name (the file was refused as lacking `stamp_ns`).
#[test]
fn a_byte_order_mark_is_not_part_of_the_header() {
    let text = "\u{feff}stamp_ns,led_id,u_px,v_px\n0,0,1.5,2.5\n";
    let frames = parse_led_tracks(text, Some(&LedTarget::default())).unwrap();
    assert_eq!((frames.len(), frames[0].points[0].uv.x), (1, 1.5));
}
