// hybridmap.v1 messages → client value types, shared by Client and ScanUploader. Internal to the
// client library (client.h itself exposes no generated types).
#ifndef HYBRIDMAP_CLIENT_PROTO_CONVERSION_H_
#define HYBRIDMAP_CLIENT_PROTO_CONVERSION_H_

#include "client/client.h"
#include "core/pose.h"
#include "hybridmap/v1/ingest.pb.h"
#include "hybridmap/v1/types.pb.h"

namespace hybridmap::client {

// The server validated and normalised the pose; an absent rotation is identity.
core::Pose FromProto(const v1::Pose& proto);
ScanState FromProto(v1::ScanState state);
RegistrationQuality FromProto(const v1::RegistrationQuality& proto);

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_PROTO_CONVERSION_H_
