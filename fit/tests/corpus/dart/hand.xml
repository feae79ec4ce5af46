<?xml version="1.0" ?>
<model version="1">
    <param name="palmScale" value="1" />
    <geom type="cube" sx="0.08" sy="0.09" sz="0.025" tx="0" ty="0.045" tz="0" rx="0" ry="0" rz="0" />
    <frame jointName="Index A/A" jointType="rotational" jointMin="-0.3" jointMax="0.3">
        <position x="0.035" y="0.09" z="0.004" />
        <orientation x="-0.1" y="0" z="0" />
        <axis x="0" y="0" z="1" />
        <frame jointName="Index F/E 1" jointType="rotational" jointMin="-1.5" jointMax="0">
            <position x="0" y="0" z="0" />
            <orientation x="0" y="0" z="0" />
            <axis x="1" y="0" z="0" />
            <geom type="sphere" sx="0.01" sy="0.01" sz="0.01" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
            <geom type="cylinder" sx="0.01" sy="0.01" sz="0.04" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
            <frame jointName="Index F/E 2" jointType="rotational" jointMin="-1.5" jointMax="0">
                <position x="0" y="0.04" z="0" />
                <orientation x="0" y="0" z="0" />
                <axis x="1" y="0" z="0" />
                <geom type="sphere" sx="0.009" sy="0.009" sz="0.009" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                <geom type="cylinder" sx="0.009" sy="0.009" sz="0.025" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                <frame jointName="Index F/E 3" jointType="rotational" jointMin="-1.5" jointMax="0">
                    <position x="0" y="0.025" z="0" />
                    <orientation x="0" y="0" z="0" />
                    <axis x="1" y="0" z="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                    <geom type="cylinder" sx="0.008" sy="0.008" sz="0.02" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0.02" tz="0" rx="0" ry="0" rz="0" />
                </frame>
            </frame>
        </frame>
    </frame>
    <frame jointName="Middle A/A" jointType="rotational" jointMin="-0.3" jointMax="0.3">
        <position x="0.01" y="0.095" z="0.004" />
        <orientation x="-0.1" y="0" z="0" />
        <axis x="0" y="0" z="1" />
        <frame jointName="Middle F/E 1" jointType="rotational" jointMin="-1.5" jointMax="0">
            <position x="0" y="0" z="0" />
            <orientation x="0" y="0" z="0" />
            <axis x="1" y="0" z="0" />
            <geom type="sphere" sx="0.01" sy="0.01" sz="0.01" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
            <geom type="cylinder" sx="0.01" sy="0.01" sz="0.04" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
            <frame jointName="Middle F/E 2" jointType="rotational" jointMin="-1.5" jointMax="0">
                <position x="0" y="0.04" z="0" />
                <orientation x="0" y="0" z="0" />
                <axis x="1" y="0" z="0" />
                <geom type="sphere" sx="0.009" sy="0.009" sz="0.009" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                <geom type="cylinder" sx="0.009" sy="0.009" sz="0.025" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                <frame jointName="Middle F/E 3" jointType="rotational" jointMin="-1.5" jointMax="0">
                    <position x="0" y="0.025" z="0" />
                    <orientation x="0" y="0" z="0" />
                    <axis x="1" y="0" z="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                    <geom type="cylinder" sx="0.008" sy="0.008" sz="0.02" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0.02" tz="0" rx="0" ry="0" rz="0" />
                </frame>
            </frame>
        </frame>
    </frame>
    <frame jointName="Ring A/A" jointType="rotational" jointMin="-0.3" jointMax="0.3">
        <position x="-0.015" y="0.09" z="0.004" />
        <orientation x="-0.1" y="0" z="0" />
        <axis x="0" y="0" z="1" />
        <frame jointName="Ring F/E 1" jointType="rotational" jointMin="-1.5" jointMax="0">
            <position x="0" y="0" z="0" />
            <orientation x="0" y="0" z="0" />
            <axis x="1" y="0" z="0" />
            <geom type="sphere" sx="0.01" sy="0.01" sz="0.01" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
            <geom type="cylinder" sx="0.01" sy="0.01" sz="0.04" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
            <frame jointName="Ring F/E 2" jointType="rotational" jointMin="-1.5" jointMax="0">
                <position x="0" y="0.04" z="0" />
                <orientation x="0" y="0" z="0" />
                <axis x="1" y="0" z="0" />
                <geom type="sphere" sx="0.009" sy="0.009" sz="0.009" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                <geom type="cylinder" sx="0.009" sy="0.009" sz="0.025" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                <frame jointName="Ring F/E 3" jointType="rotational" jointMin="-1.5" jointMax="0">
                    <position x="0" y="0.025" z="0" />
                    <orientation x="0" y="0" z="0" />
                    <axis x="1" y="0" z="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                    <geom type="cylinder" sx="0.008" sy="0.008" sz="0.02" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0.02" tz="0" rx="0" ry="0" rz="0" />
                </frame>
            </frame>
        </frame>
    </frame>
    <frame jointName="Pinky A/A" jointType="rotational" jointMin="-0.3" jointMax="0.3">
        <position x="-0.035" y="0.08" z="0.004" />
        <orientation x="-0.1" y="0" z="0" />
        <axis x="0" y="0" z="1" />
        <frame jointName="Pinky F/E 1" jointType="rotational" jointMin="-1.5" jointMax="0">
            <position x="0" y="0" z="0" />
            <orientation x="0" y="0" z="0" />
            <axis x="1" y="0" z="0" />
            <geom type="sphere" sx="0.01" sy="0.01" sz="0.01" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
            <geom type="cylinder" sx="0.01" sy="0.01" sz="0.04" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
            <frame jointName="Pinky F/E 2" jointType="rotational" jointMin="-1.5" jointMax="0">
                <position x="0" y="0.04" z="0" />
                <orientation x="0" y="0" z="0" />
                <axis x="1" y="0" z="0" />
                <geom type="sphere" sx="0.009" sy="0.009" sz="0.009" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                <geom type="cylinder" sx="0.009" sy="0.009" sz="0.025" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                <frame jointName="Pinky F/E 3" jointType="rotational" jointMin="-1.5" jointMax="0">
                    <position x="0" y="0.025" z="0" />
                    <orientation x="0" y="0" z="0" />
                    <axis x="1" y="0" z="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                    <geom type="cylinder" sx="0.008" sy="0.008" sz="0.02" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0.02" tz="0" rx="0" ry="0" rz="0" />
                </frame>
            </frame>
        </frame>
    </frame>
    <frame jointName="Thumb A/A" jointType="rotational" jointMin="-0.3" jointMax="0.3">
        <position x="0.03" y="0.02" z="0.004" />
        <orientation x="-1.2" y="0.9" z="-1.8" />
        <axis x="0" y="0" z="1" />
        <frame jointName="Thumb F/E 1" jointType="rotational" jointMin="-1.5" jointMax="0">
            <position x="0" y="0" z="0" />
            <orientation x="0" y="0" z="0" />
            <axis x="1" y="0" z="0" />
            <geom type="sphere" sx="0.01" sy="0.01" sz="0.01" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
            <geom type="cylinder" sx="0.01" sy="0.01" sz="0.04" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
            <frame jointName="Thumb F/E 2" jointType="rotational" jointMin="-1.5" jointMax="0">
                <position x="0" y="0.04" z="0" />
                <orientation x="0" y="0" z="0" />
                <axis x="1" y="0" z="0" />
                <geom type="sphere" sx="0.009" sy="0.009" sz="0.009" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                <geom type="cylinder" sx="0.009" sy="0.009" sz="0.025" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                <frame jointName="Thumb F/E 3" jointType="rotational" jointMin="-1.5" jointMax="0">
                    <position x="0" y="0.025" z="0" />
                    <orientation x="0" y="0" z="0" />
                    <axis x="1" y="0" z="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0" tz="0" rx="0" ry="0" rz="0" />
                    <geom type="cylinder" sx="0.008" sy="0.008" sz="0.02" tx="0" ty="0" tz="0" rx="-1.5708" ry="0" rz="0" />
                    <geom type="sphere" sx="0.008" sy="0.008" sz="0.008" tx="0" ty="0.02" tz="0" rx="0" ry="0" rz="0" />
                </frame>
            </frame>
        </frame>
    </frame>
</model>
