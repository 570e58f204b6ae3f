//! The enumerations of a scene, and their mapping to the `amp.v1` enum values.
//!
//! Each domain enum lists its variants in proto order in `ALL`, so the proto value of a variant
//! is its position plus one (0 is the proto's UNSPECIFIED, which no valid scene carries).

use amp_proto::amp::v1 as pb;

macro_rules! proto_enum {
    ($(#[$meta:meta])* $name:ident => $proto:ty { $($(#[$vmeta:meta])* $variant:ident),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum $name {
            $($(#[$vmeta])* $variant),+
        }

        impl $name {
            /// Every variant, in proto order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The variant of a proto enum value; `None` for UNSPECIFIED and unknown values.
            pub fn from_proto(value: i32) -> Option<Self> {
                let index = usize::try_from(value).ok()?.checked_sub(1)?;
                Self::ALL.get(index).copied()
            }

            /// The proto enum value of this variant.
            pub fn to_proto(self) -> $proto {
                match self {
                    $($name::$variant => <$proto>::$variant),+
                }
            }

            /// Position in [`Self::ALL`]: a dense index for embedding tables.
            pub fn index(self) -> usize {
                self as usize
            }
        }
    };
}

proto_enum! {
    /// What kind of road user an agent is.
    AgentType => pb::AgentType {
        /// Cars, vans, trucks, buses.
        Vehicle,
        /// People on foot.
        Pedestrian,
        /// Bicycles and their riders.
        Cyclist,
        /// Anything else; context only, never predicted.
        Other,
    }
}

impl AgentType {
    /// Whether agents of this kind can be focal (the model has goal anchors for them).
    pub fn is_predictable(self) -> bool {
        self != AgentType::Other
    }
}

proto_enum! {
    /// What kind of map element a polyline is (WOMD's feature kinds with their subtypes).
    PolylineType => pb::PolylineType {
        /// Lane centre of unknown kind.
        LaneUndefined,
        /// Freeway lane centre.
        LaneFreeway,
        /// Surface street lane centre.
        LaneSurfaceStreet,
        /// Bike lane centre.
        LaneBike,
        /// Painted line of unknown kind.
        RoadLineUnknown,
        /// Broken single white line.
        RoadLineBrokenSingleWhite,
        /// Solid single white line.
        RoadLineSolidSingleWhite,
        /// Solid double white line.
        RoadLineSolidDoubleWhite,
        /// Broken single yellow line.
        RoadLineBrokenSingleYellow,
        /// Broken double yellow line.
        RoadLineBrokenDoubleYellow,
        /// Solid single yellow line.
        RoadLineSolidSingleYellow,
        /// Solid double yellow line.
        RoadLineSolidDoubleYellow,
        /// Passing double yellow line.
        RoadLinePassingDoubleYellow,
        /// Road edge of unknown kind.
        RoadEdgeUnknown,
        /// Kerb or barrier with no traffic beyond it.
        RoadEdgeBoundary,
        /// Median separating traffic.
        RoadEdgeMedian,
        /// A stop sign, as a short segment through its position.
        StopSign,
        /// Crosswalk outline (closed).
        Crosswalk,
        /// Speed bump outline (closed).
        SpeedBump,
        /// Driveway outline (closed).
        Driveway,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proto_values_round_trip_and_reject_unspecified_and_unknown() {
        for &kind in AgentType::ALL {
            assert_eq!(AgentType::from_proto(kind.to_proto() as i32), Some(kind));
        }
        for &kind in PolylineType::ALL {
            assert_eq!(PolylineType::from_proto(kind.to_proto() as i32), Some(kind));
        }
        assert_eq!(AgentType::ALL.len(), 4);
        assert_eq!(PolylineType::ALL.len(), 20);
        for bad in [0, -1, 21, i32::MAX, i32::MIN] {
            assert_eq!(PolylineType::from_proto(bad), None, "{bad}");
        }
        assert_eq!(AgentType::from_proto(5), None);
    }
}
