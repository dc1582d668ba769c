//! Any bytes as a logged camera image: the first byte picks PNG or a raw encoding (with the next
//! ten bytes its width, height, step and byte order), the rest is the data. Decoding gives an
//! image of exactly width × height pixels or a typed error, never a panic, never an allocation
//! beyond the size limit.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pbvs_datasets::image::{ImageData, LoggedImage};

fuzz_target!(|data: &[u8]| {
    let image = pbvs_datasets::image::fuzz_case(data);
    if let Ok(d) = image.decode() {
        assert_eq!(d.pixels.len() as u64, u64::from(d.width) * u64::from(d.height));
        if let ImageData::Raw { width, height, .. } = image.data {
            assert_eq!((d.width, d.height), (width, height));
        }
    }
    let _: &LoggedImage = &image;
});
