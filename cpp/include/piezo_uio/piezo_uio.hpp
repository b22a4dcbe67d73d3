// piezo_uio: umbrella header of the header-only core.
//   #include <piezo_uio/piezo_uio.hpp>
#pragma once

#include "asymmetric_pi.hpp"
#include "creep.hpp"
#include "detail/common.hpp"
#include "discrete_lti.hpp"
#include "everett.hpp"
#include "front_end.hpp"
#include "hysteresis_matrix.hpp"
#include "initial_state.hpp"
#include "observer.hpp"
#include "plant.hpp"
#include "prandtl_ishlinskii.hpp"
#include "preisach.hpp"
#include "sizes.hpp"
