//! Fuzz target `session_create`: [`deformd::fuzzing::session_create`] must not panic or hang
//! on any input (its properties are asserted inside).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = deformd::fuzzing::session_create(data);
});
