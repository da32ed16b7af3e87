#pragma once
// plugflow analysis library: profiles, steady state, plug width, rheology,
// contact lifetimes and phase diagrams from the files a run writes (issue 4).
