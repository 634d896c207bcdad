// The flags of the eye's chromatic aberration and of diffraction (`--lca`,
// `--diffraction`); what they do is view/lca_render.h's (the renderer:
// view/held_renderer.h; the point spread: `lgtsim psf`).
#pragma once
#include <CLI/CLI.hpp>

#include "view/lca_render.h"

namespace lgtsim::cli {

// Adds --lca (off by default; docs/model-choices.md says why).
void AddLcaOption(CLI::App* app, bool& lca);
// Adds --diffraction (off by default; docs/model-choices.md says why).
void AddDiffractionOption(CLI::App* app, bool& diffraction);

}  // namespace lgtsim::cli
