// piezo_uio: the bound sizes of the paper's model and of the general front end, and the instantiations
// that the Python module (bindings/) and a firmware build use, by name.
#pragma once

#include <Eigen/Core>

#include "front_end.hpp"
#include "hysteresis_matrix.hpp"
#include "observer.hpp"
#include "plant.hpp"
#include "prandtl_ishlinskii.hpp"

namespace piezo_uio {

//! Sizes of the paper's model: 4 transfers of order 3, 15 hysterons per PI.
constexpr int kPaperStates = 12;
constexpr int kPaperHysterons = 15;
//! Internal observer states of the bound / exported fixed-size runtime (designs are zero-padded).
constexpr int kPaperObserverStates = 20;
//! The general front end (model file version 2): a 32-cell Preisach or everett operator and at most 4
//! creep modes per transfer (docs/hysteresis.md).
constexpr int kGeneralPreisachCells = 32;
constexpr int kMaxCreepModes = 4;

// ---- the paper's sizes: classical PI front end ----------------------------------------------------
template <typename Scalar>
using PaperPlant = Plant<Scalar, kPaperStates, kPaperHysterons>;
using PaperPlantd = PaperPlant<double>;
using PaperPlantf = PaperPlant<float>;

template <typename Scalar>
using PaperObserver = Observer<Scalar, kPaperObserverStates, kPaperStates, kPaperHysterons>;
using PaperObserverd = PaperObserver<double>;
using PaperObserverf = PaperObserver<float>;

using PrandtlIshlinskii15d = PrandtlIshlinskii<double, kPaperHysterons>;
using PrandtlIshlinskii15f = PrandtlIshlinskii<float, kPaperHysterons>;

// ---- the paper's sizes: the general front end (15 hysterons, 32 cells, 4 creep modes) ---------------
template <typename Scalar>
using GeneralFrontEnd = FrontEnd<Scalar, kPaperHysterons, kGeneralPreisachCells, kMaxCreepModes>;
template <typename Scalar>
using GeneralObserver = Observer<Scalar, kPaperObserverStates, kPaperStates, kPaperHysterons, GeneralFrontEnd<Scalar>>;
template <typename Scalar>
using GeneralPlant = Plant<Scalar, kPaperStates, kPaperHysterons, GeneralFrontEnd<Scalar>>;

// ---- any sizes (sized at configure time; the step still allocates nothing) -------------------------
template <typename Scalar>
using DynamicPI = PrandtlIshlinskii<Scalar, Eigen::Dynamic>;
template <typename Scalar>
using DynamicFrontEnd = FrontEnd<Scalar, Eigen::Dynamic, Eigen::Dynamic, kMaxCreepModes>;
template <typename Scalar>
using DynamicPlant = Plant<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
template <typename Scalar>
using DynamicObserver = Observer<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>;
template <typename Scalar>
using DynamicGeneralPlant = Plant<Scalar, Eigen::Dynamic, Eigen::Dynamic, DynamicFrontEnd<Scalar>>;
template <typename Scalar>
using DynamicGeneralObserver = Observer<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic, DynamicFrontEnd<Scalar>>;

}  // namespace piezo_uio
