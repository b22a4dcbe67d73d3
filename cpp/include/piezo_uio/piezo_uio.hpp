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
#include "observer.hpp"
#include "plant.hpp"
#include "prandtl_ishlinskii.hpp"
#include "preisach.hpp"

namespace piezo_uio {

//! Sizes of the paper's model: 4 transfers of order 3, 15 hysterons per PI.
constexpr int kPaperStates = 12;
constexpr int kPaperHysterons = 15;
//! Internal observer states of the bound / exported fixed-size runtime (designs are zero-padded).
constexpr int kPaperObserverStates = 20;

template <typename Scalar>
using PaperPlant = Plant<Scalar, kPaperStates, kPaperHysterons>;
using PaperPlantd = PaperPlant<double>;
using PaperPlantf = PaperPlant<float>;

template <typename Scalar>
using PaperObserver = Observer<Scalar, kPaperObserverStates, kPaperStates, kPaperHysterons>;
using PaperObserverd = PaperObserver<double>;
using PaperObserverf = PaperObserver<float>;

//! The general front end (model file version 2) with room for the paper's 15 hysterons, a 32-cell
//! Preisach or everett operator and 4 creep modes per transfer, and the observer / plant running it.
constexpr int kGeneralPreisachCells = 32;
constexpr int kMaxCreepModes = 4;
template <typename Scalar>
using GeneralFrontEnd = FrontEnd<Scalar, kPaperHysterons, kGeneralPreisachCells, kMaxCreepModes>;
template <typename Scalar>
using GeneralObserver = Observer<Scalar, kPaperObserverStates, kPaperStates, kPaperHysterons, GeneralFrontEnd<Scalar>>;
template <typename Scalar>
using GeneralPlant = Plant<Scalar, kPaperStates, kPaperHysterons, GeneralFrontEnd<Scalar>>;

using PrandtlIshlinskii15d = PrandtlIshlinskii<double, kPaperHysterons>;
using PrandtlIshlinskii15f = PrandtlIshlinskii<float, kPaperHysterons>;

}  // namespace piezo_uio
