//! Fuzz target `handles_update`: [`deformd::fuzzing::handles_update`] must not panic or hang
//! on any input (its properties are asserted inside).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = deformd::fuzzing::handles_update(data);
});
