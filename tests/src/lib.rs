//! Cross-crate tests of hilrig live in `tests/tests/`: closed loops of plant-model, firmware-core
//! and the protocol in one process over the same bytes a serial link carries.

#![forbid(unsafe_code)]
