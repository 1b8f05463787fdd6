//! Fuzzes the ACT checkpoint's `config.json` reader (LeRobot's policy configuration):
//! any text is read or refused with an error naming the key, and a configuration that
//! is read has the sizes the loader then allocates for within its bounds.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tonav_policy::act::{ActConfig, MAX_CONFIG_SIZE, MAX_IMAGE_SIDE_PX};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = ActConfig::from_json(text) {
        assert!(config.chunk_size <= MAX_CONFIG_SIZE && config.dim_model <= MAX_CONFIG_SIZE);
        for camera in &config.cameras {
            assert!(camera.width <= MAX_IMAGE_SIDE_PX && camera.height <= MAX_IMAGE_SIDE_PX);
        }
    }
});
