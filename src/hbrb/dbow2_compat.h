// The one header a DBoW2-based SLAM system includes: hbrb::dbow2::Vocabulary
// (DBoW2's vocabulary interface, local or remote), DBoW2's BowVector and
// FeatureVector types, the pinned Connection and ORB-SLAM's keyframe
// database as a service. C++11.
#pragma once

#include "hbrb/client/connection.h"
#include "hbrb/client/dbow2_compat.h"
#include "hbrb/client/dbow2_types.h"
#include "hbrb/client/keyframe_database_client.h"
