//! Fuzzes the mission configuration file (`tonav --config`): any text loads or is
//! refused with an error naming the field; what loads is valid all the way down.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tonav::mission::MissionConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = MissionConfig::from_toml_str(text) {
        config.validate().expect("a loaded configuration validates");
        config
            .manipulation
            .gains(None)
            .expect("loaded gains are in range");
    }
});
