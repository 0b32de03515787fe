//! Fuzz target for the record decoder (`coordinet_app::wire::Decoder`) and the frame-file header.
//!
//! Arbitrary bytes go through the streaming decoder; it must never panic, and every record it
//! returns must re-encode to a frame that decodes to the same record (compared by its encoding,
//! so NaN payloads count). The first 16 bytes are also parsed as a frame-file header; a header
//! that parses must write back the same bytes.
#![no_main]

use coordinet_app::frame_file::FrameFileHeader;
use coordinet_app::wire::{Decoder, MAX_FRAME_LEN};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut decoder = Decoder::new();
    for record in decoder.feed(data).flatten() {
        let mut frame = [0u8; MAX_FRAME_LEN];
        let n = record.encode(&mut frame);
        let again = Decoder::new().feed(&frame[..n]).next();
        let Some(Ok(back)) = again else { panic!("{record:?} re-encoded does not decode: {again:?}") };
        let mut frame2 = [0u8; MAX_FRAME_LEN];
        let m = back.encode(&mut frame2);
        assert_eq!(frame[..n], frame2[..m], "round trip changed {record:?}");
    }
    if let Some(head) = data.first_chunk::<16>()
        && let Ok(h) = FrameFileHeader::parse(head)
    {
        assert_eq!(&h.to_bytes(), head);
    }
});
