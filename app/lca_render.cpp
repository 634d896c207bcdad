#include "app/lca_render.h"

namespace lgtsim::cli {

void AddLcaOption(CLI::App* app, bool& lca) {
  app->add_flag(
         "--lca", lca,
         "the eye's longitudinal chromatic aberration (Thibos et al. 1992): each channel rendered with its "
         "own defocus at 611/549/464 nm against the refraction at 555 nm [default: off]")
      ->group("Eye");
}

void AddDiffractionOption(CLI::App* app, bool& diffraction) {
  app->add_flag("--diffraction", diffraction,
                "diffraction by the pupil: the image convolved with the Airy pattern (first zero 1.22 lambda "
                "/ A) at "
                "each channel's wavelength (611/549/464 nm; psf: 555 nm unless --lca) [default: off]")
      ->group("Eye");
}

}  // namespace lgtsim::cli
