// Umbrella header for the skeleton module: canonical joints, name mapping,
// forward kinematics and body scale. See each header for its contract.
#pragma once

#include "engine/skeleton/body_scale.h"
#include "engine/skeleton/canonical.h"
#include "engine/skeleton/forward_kinematics.h"
#include "engine/skeleton/joint_mapping.h"
