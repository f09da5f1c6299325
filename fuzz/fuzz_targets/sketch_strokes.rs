//! Fuzz target `sketch_strokes`: [`deformd::fuzzing::sketch_strokes`] must not panic or hang
//! on any input (its properties are asserted inside).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = deformd::fuzzing::sketch_strokes(data);
});
