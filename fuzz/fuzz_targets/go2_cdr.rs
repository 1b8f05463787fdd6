//! Fuzzes the Go2 CDR decoders (the sport `Request` and `SportModeState` as DDS delivers
//! them): nothing may panic, and whatever decodes re-encodes in its own encoding and
//! decodes again to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tonav_hw::go2::cdr::{CdrMessage, Encoding};
use tonav_hw::go2::{Request, SportModeState};

fn round_trips<M: CdrMessage>(bytes: &[u8]) {
    let Ok(value) = M::from_payload(bytes) else {
        return;
    };
    for (xcdr2, big_endian) in [(false, false), (false, true), (true, false), (true, true)] {
        let encoding = Encoding { xcdr2, big_endian };
        let Ok(payload) = value.to_payload(encoding) else {
            continue;
        };
        let again = M::from_payload(&payload).expect("a value this crate encoded decodes");
        assert_eq!(again.to_payload(encoding).ok(), Some(payload));
    }
}

fuzz_target!(|data: &[u8]| {
    round_trips::<Request>(data);
    round_trips::<SportModeState>(data);
});
