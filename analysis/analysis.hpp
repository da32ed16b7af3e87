#pragma once
// plugflow analysis library: reads what runs wrote (dump.h5, contacts.h5,
// scene.toml), never engine internals; one file per measurement (SPEC 4).
